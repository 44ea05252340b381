"""Headless Chromium (Debian's ``chromium``) for the recording tests: screenshots of a page at
an animation time, the page's DOM after its scripts ran, and values read back from the page.

The browser is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: JSON
messages, each ended by a NUL byte, in on fd 3 and out on fd 4), and every step waits on what
the page itself reports: its status line reads ``ready`` once the viewer has loaded the
animation and seeked to the requested time, then a few animation frames are drawn before
anything is read. No virtual-time budget and no guessed sleep: those let a loaded machine
(or a newer Chromium, whose virtual clock waits on real frames) run past a fixed timeout.
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",  # WebGL in software, asked for (no deprecated fallback)
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--remote-debugging-pipe",
]
#: A browser that has not finished within the timeout is killed with its whole process group
#: and started again, at most this many times in all.
ATTEMPTS = 3
#: Seconds one browser may take from its start to the value read back.
TIMEOUT = 120.0
#: Animation frames drawn after the page reported ``ready`` before it is read.
FRAMES = 3
WIDTH, HEIGHT = 1280, 720


def chromium() -> str:
    """The browser's path; an error that says how to install it when it is missing."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    raise RuntimeError(
        "the browser tests need Debian's chromium: apt-get install chromium "
        "(.ci/run installs it); or deselect them with -m 'not browser'"
    )


class BrowserError(RuntimeError):
    """The browser answered a command with an error, or did not answer in time."""


class _Session:
    """One headless Chromium with one page open at ``url``, driven over the DevTools pipe."""

    def __init__(self, url: str, size: tuple[int, int], deadline: float):
        self.deadline = deadline
        self._profile = tempfile.TemporaryDirectory()
        self._log = tempfile.TemporaryFile(mode="w+")
        cmd_r, self._cmd_w = os.pipe()  # we write commands, the browser reads them on fd 3
        self._out_r, out_w = os.pipe()  # the browser writes answers on fd 4, we read them
        args = [chromium(), *FLAGS, f"--user-data-dir={self._profile.name}"]
        args += [f"--window-size={size[0]},{size[1]}", "about:blank"]
        self.proc = subprocess.Popen(
            ["bash", "-c", f'exec "$@" 3<&{cmd_r} 4>&{out_w}', "bash", *args],
            pass_fds=(cmd_r, out_w),
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=self._log,
            start_new_session=True,
        )
        os.close(cmd_r)
        os.close(out_w)
        self._buf = b""
        self._next_id = 0
        targets = self.call("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        self.session = self.call(
            "Target.attachToTarget", {"targetId": page["targetId"], "flatten": True}
        )["sessionId"]
        # The viewport exactly ``size`` (a headless window of that size has a smaller one),
        # set before the page loads so that it lays out once, at that size.
        metrics = {"width": size[0], "height": size[1], "deviceScaleFactor": 1, "mobile": False}
        self.call("Emulation.setDeviceMetricsOverride", metrics, page=True)
        self.call("Page.navigate", {"url": url}, page=True)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait()
        os.close(self._cmd_w)
        os.close(self._out_r)
        self._log.close()
        self._profile.cleanup()

    def log_tail(self, n: int = 2000) -> str:
        self._log.seek(0)
        return self._log.read()[-n:]

    def _read_message(self) -> dict:
        while b"\0" not in self._buf:
            left = self.deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("the browser did not answer in time")
            ready, _, _ = select.select([self._out_r], [], [], left)
            if ready:
                chunk = os.read(self._out_r, 1 << 20)
                if not chunk:
                    raise BrowserError("the browser exited: " + self.log_tail())
                self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, params: dict | None = None, page: bool = False) -> dict:
        """Sends one command (to the page when ``page``, else to the browser) and returns its
        result; events that arrive meanwhile are dropped."""
        self._next_id += 1
        msg: dict = {"id": self._next_id, "method": method, "params": params or {}}
        if page:
            msg["sessionId"] = self.session
        data = json.dumps(msg).encode() + b"\0"
        while data:
            data = data[os.write(self._cmd_w, data) :]
        while True:
            answer = self._read_message()
            if answer.get("id") != self._next_id:
                continue
            if "error" in answer:
                raise BrowserError(f"{method}: {answer['error']}")
            return answer["result"]

    def evaluate(self, expression: str, await_promise: bool = False):
        """The JSON value of a JavaScript expression in the page."""
        result = self.call(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": await_promise},
            page=True,
        )
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            text = details.get("exception", {}).get("description") or details.get("text")
            raise BrowserError(f"the page script failed: {text}")
        return result["result"].get("value")

    def wait_ready(self) -> None:
        """Returns once the page's status reads ``ready`` (the viewer loaded the animation and
        seeked to the ``#t=`` time) and FRAMES more animation frames were drawn."""
        status = (
            "(function () { var s = document.getElementById('drake-mm-status');"
            " return s ? s.textContent : null; })()"
        )
        while not str(self.evaluate(status) or "").startswith("ready"):
            if time.monotonic() > self.deadline:
                raise TimeoutError("the page never reported ready")
            time.sleep(0.05)
        frames = (
            "new Promise(function (done) { var n = 0; (function f() {"
            f" if (++n > {FRAMES}) {{ done(true); }} else {{ requestAnimationFrame(f); }}"
            " })(); })"
        )
        self.evaluate(frames, await_promise=True)


def _with_page(page: Path, t: float, size: tuple[int, int], read):
    """``read(session)`` on ``page`` opened paused at animation time ``t`` (s), once it is
    ready; a browser that fails or hangs is killed and started again (ATTEMPTS in all)."""
    url = f"file://{Path(page).resolve()}#t={t}"
    for attempt in range(1, ATTEMPTS + 1):
        session = _Session(url, size, time.monotonic() + TIMEOUT)
        try:
            session.wait_ready()
            return read(session)
        except (TimeoutError, BrowserError) as err:
            if attempt == ATTEMPTS:
                raise BrowserError(f"{err} ({url}); browser log: {session.log_tail()}") from err
        finally:
            session.close()
    raise AssertionError("unreachable")


def screenshot(page: Path, t: float, out: Path) -> Path:
    """PNG of ``page`` paused at animation time ``t`` (s), WIDTH x HEIGHT."""

    def shot(s: _Session) -> bytes:
        return base64.b64decode(s.call("Page.captureScreenshot", {"format": "png"}, True)["data"])

    Path(out).write_bytes(_with_page(page, t, (WIDTH, HEIGHT), shot))
    return out


def dom(page: Path, t: float) -> str:
    """The page's DOM after its scripts ran, paused at animation time ``t`` (s) (offline: a
    file:// URL, no server)."""
    return _with_page(
        page, t, (WIDTH, HEIGHT), lambda s: s.evaluate("document.documentElement.outerHTML")
    )


def probe(page: Path, t: float, script: str, size: tuple[int, int] = (WIDTH, HEIGHT)):
    """Runs ``script`` (the body of a JavaScript function returning a JSON-able value) in
    ``page`` opened paused at animation time ``t`` (s), once the viewer has drawn a few
    frames; returns the value. The page file is not changed."""
    return _with_page(page, t, size, lambda s: s.evaluate(f"(function () {{ {script} }})()"))

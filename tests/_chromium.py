"""Headless Chromium (Debian's ``chromium``) for the recording tests: screenshots of a page at
an animation time, and the page's DOM after its scripts ran."""

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
]
#: A browser that has not answered within the timeout (seen once in CI, while it read the DOM
#: of a playing page, see :func:`dom`) is killed with its whole process group and started
#: again, at most this many times in all.
ATTEMPTS = 3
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


def _run(args: list[str], timeout: float = 90) -> str:
    for attempt in range(1, ATTEMPTS + 1):
        with tempfile.TemporaryDirectory() as profile:
            cmd = [chromium(), *FLAGS, f"--user-data-dir={profile}", *args]
            proc = subprocess.Popen(
                cmd,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                start_new_session=True,
            )
            try:
                out, err = proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.communicate()
                if attempt == ATTEMPTS:
                    raise
                continue
        if proc.returncode != 0:
            raise subprocess.CalledProcessError(proc.returncode, cmd, out, err)
        return out
    raise AssertionError("unreachable")


def screenshot(page: Path, t: float, out: Path) -> Path:
    """PNG of ``page`` paused at animation time ``t`` (s), WIDTH x HEIGHT."""
    _run(
        [
            f"--window-size={WIDTH},{HEIGHT}",
            "--virtual-time-budget=12000",
            f"--screenshot={out}",
            f"file://{Path(page).resolve()}#t={t}",
        ]
    )
    return out


def dom(page: Path, t: float) -> str:
    """The page's DOM after its scripts ran, paused at animation time ``t`` (s) (offline: a
    file:// URL, no server). Paused, because a playing page renders every frame in software
    and headless Chromium's virtual clock then runs ~10x slower than the wall clock."""
    return _run(
        ["--virtual-time-budget=12000", "--dump-dom", f"file://{Path(page).resolve()}#t={t}"]
    )


_PROBE = """<script>
(function () {
  var frames = 0;
  function run() {
    var status = document.getElementById('drake-mm-status');
    if (!status || status.textContent.indexOf('ready') !== 0 || ++frames < 3) {
      requestAnimationFrame(run);
      return;
    }
    var out;
    try {
      out = (function () { %s })();
    } catch (e) {
      out = {probe_error: String(e)};
    }
    var pre = document.createElement('pre');
    pre.id = 'drake-mm-probe';
    pre.textContent = JSON.stringify(out);
    document.body.appendChild(pre);
  }
  requestAnimationFrame(run);
})();
</script>"""


def probe(page: Path, t: float, script: str, size: tuple[int, int] = (WIDTH, HEIGHT)):
    """Runs ``script`` (the body of a JavaScript function returning a JSON-able value) in a
    copy of ``page`` opened paused at animation time ``t`` (s), once the viewer has drawn a
    few frames; returns the value. The page itself is not changed."""
    import html
    import json
    import re

    page = Path(page)
    text = page.read_text()
    idx = text.rfind("</body>")
    copy = page.with_name(page.stem + ".probe.html")
    copy.write_text(text[:idx] + _PROBE % script + text[idx:])
    try:
        for budget in (20000, 60000):  # virtual ms; a loaded machine renders fewer frames
            dom = _run(
                [
                    f"--window-size={size[0]},{size[1]}",
                    f"--virtual-time-budget={budget}",
                    "--dump-dom",
                    f"file://{copy.resolve()}#t={t}",
                ]
            )
            m = re.search(r'<pre id="drake-mm-probe">(.*?)</pre>', dom, re.S)
            if m is not None:
                break
    finally:
        copy.unlink(missing_ok=True)
    if m is None:
        raise AssertionError("the probe did not run: " + dom[-2000:])
    value = json.loads(html.unescape(m.group(1)))
    if isinstance(value, dict) and "probe_error" in value:
        raise AssertionError(f"the probe failed: {value['probe_error']}")
    return value

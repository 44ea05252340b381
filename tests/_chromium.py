"""Headless Chromium (Debian's ``chromium``) for the recording tests: screenshots of a page at
an animation time, and the page's DOM after its scripts ran."""

import shutil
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
]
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


def _run(args: list[str], timeout: float = 120) -> str:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [chromium(), *FLAGS, f"--user-data-dir={profile}", *args]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=True)
    return done.stdout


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


def dom(page: Path) -> str:
    """The page's DOM after its scripts ran (offline: a file:// URL, no server)."""
    return _run(["--virtual-time-budget=12000", "--dump-dom", f"file://{Path(page).resolve()}"])

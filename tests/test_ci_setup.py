"""The test set-up a new user meets: without Debian's chromium the browser tests are skipped
with the command that installs it, and under ``CI=true`` they fail (CI must not pass quietly
without them)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _browser_tests(tmp_path: Path, **env: str) -> subprocess.CompletedProcess:
    """The browser tests of one recording in a child pytest whose PATH has no chromium."""
    no_browser = tmp_path / "bin"
    no_browser.mkdir(exist_ok=True)
    child_env = {k: v for k, v in os.environ.items() if k != "CI"}
    child_env.update(PATH=str(no_browser), **env)
    cmd = [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider"]
    cmd += ["tests/test_browser.py", "-k", "show and not policy and not plan"]
    return subprocess.run(cmd, cwd=ROOT, env=child_env, capture_output=True, text=True)


def test_browser_tests_without_chromium_are_skipped_with_the_command(tmp_path):
    done = _browser_tests(tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "1 skipped" in done.stdout and "sudo apt-get install chromium" in done.stdout


def test_browser_tests_without_chromium_fail_under_ci(tmp_path):
    done = _browser_tests(tmp_path, CI="true")
    assert done.returncode == 1, done.stdout + done.stderr
    assert "1 failed" in done.stdout and "apt-get install chromium" in done.stdout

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


def _pyproject() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_ci_runs_the_style_and_type_check_before_the_tests():
    """``.ci/run`` ran ``make test`` only: ``make check`` was never enforced."""
    steps = [line.strip() for line in (ROOT / ".ci/run").read_text().splitlines()]
    assert "make check" in steps and "make test" in steps
    assert steps.index("make check") < steps.index("make test")


def test_the_version_is_written_once_and_the_changelog_starts_at_it():
    """pyproject.toml and drake_mm/__init__.py both wrote the version; now pyproject reads
    ``drake_mm.__version__`` (setuptools' dynamic version) and the installed metadata and
    CHANGELOG.md's newest entry agree with it."""
    from importlib.metadata import version

    import drake_mm

    project = _pyproject()
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    dynamic = project["tool"]["setuptools"]["dynamic"]["version"]
    assert dynamic == {"attr": "drake_mm.__version__"}
    assert version("drake-mm") == drake_mm.__version__
    entries = [
        line for line in (ROOT / "CHANGELOG.md").read_text().splitlines() if line.startswith("## ")
    ]
    assert entries and entries[0].split()[1] == drake_mm.__version__


def test_every_package_of_the_tree_is_installed():
    """``rl.learn`` was missing from the package list: a wheel install had no trainer."""
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    for top in ("drake_mm", "optimization", "rl"):
        for init in (ROOT / top).rglob("__init__.py"):
            package = ".".join(init.parent.relative_to(ROOT).parts)
            assert package in listed, package


def test_the_core_runs_without_the_optional_extras(tmp_path):
    """Without ray, onnx and onnxruntime (made unimportable in the child): an evaluation
    runs, and the two commands that need an extra fail in one line naming it."""
    code = (
        "import sys; sys.modules.update(ray=None, onnx=None, onnxruntime=None); "
        "from drake_mm.cli import main; sys.exit(main(sys.argv[1:]))"
    )

    def drake_mm(*argv: str) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "-c", code, *argv]
        return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)

    extras = _pyproject()["project"]["optional-dependencies"]
    core = " ".join(_pyproject()["project"]["dependencies"])
    assert "ray" in " ".join(extras["ray"]) and "onnxruntime" in " ".join(extras["onnx"])
    assert "ray" not in core and "onnx" not in core and "rich" not in core
    assert any("drake-mm[ray,onnx]" in d for d in extras["dev"])
    common = ["--methods", "ours-3j", "--episodes", "1", "--quiet"]
    done = drake_mm("evaluate", *common, "--out", str(tmp_path / "local"))
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "local" / "episodes.csv").exists()
    done = drake_mm("evaluate", *common, "--engine", "ray", "--out", str(tmp_path / "ray"))
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "install drake-mm[ray]" in done.stderr
    done = drake_mm("export-policy", "--onnx", str(tmp_path / "onnx"))
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "export-policy --onnx needs onnx" in done.stderr and "drake-mm[onnx]" in done.stderr
    assert not (tmp_path / "onnx").exists()

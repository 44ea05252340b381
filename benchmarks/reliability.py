"""Regenerates RELIABILITY.md: the fault, fuzz and bad-input tests of the project, run group by
group, with how many cases each group tried and passed.

Run: ``make reliability`` (or ``.venv/bin/python benchmarks/reliability.py``).
"""

import datetime as dt
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

GROUPS = [
    (
        "Policy files cannot run code",
        "tests/test_policy_io.py",
        "tensors-only policy files, SHA-256 of the weights, a crafted pickle refused without "
        "running, damaged / swapped weights named, SB3 zips only with --trust-pickle",
    ),
    (
        "ONNX export",
        "tests/test_onnx_export.py",
        "onnxruntime's actions equal torch's to 1e-5 (10k observations per layer, 2 policies), "
        "the composite glue, a missing policy",
    ),
    (
        "Crash-proof training",
        "-m '' tests/test_rl_training.py -k 'sigterm or sigkill or refuses or damaged or resume "
        "or corrupt or missing or extend'",
        "SIGTERM writes a checkpoint and resume finishes the layer; kill -9 at a random "
        "instant, then resume finishes with every step; a truncated checkpoint is "
        "skipped for the older one; resume refuses another seed or budget; damaged curve and "
        "BP-Net files; frozen layers unchanged across a resume; --extend continues a finished "
        "layer",
    ),
    (
        "Crash-proof IRM build",
        "tests/test_irm.py -k 'killed or corrupt or stale or interrupted or unwritable or midway'",
        "kill -TERM / -KILL at seeded random instants of a running `irm`, then a re-run writes "
        "the map of an uninterrupted run (array for array), TERM exits 130 in one line with no "
        "worker left; corrupt, stale and unwritable caches; a save killed midway",
    ),
    (
        "Meshcat on this machine only",
        "tests/test_meshcat.py tests/test_static_meshcat.py",
        "listens on loopback only (from /proc/net/tcp), --host opens it with a warning, busy "
        "port and out-of-range ports are errors; --html starts no server and writes Drake's "
        "page message for message",
    ),
    (
        "Scenario values",
        "tests/test_fuzz_scenario.py tests/test_config.py",
        "every numeric key set to NaN, ±inf, -1, 0, 1e12: one-line error naming the key, or "
        "a valid run; unknown keys, files, names",
    ),
    (
        "CLI inputs",
        "tests/test_fuzz_cli.py tests/test_cli.py tests/test_evaluation.py tests/test_recording.py "
        "-k 'garbage or cover or error or bad or refuse or duplicate or unknown or out or "
        "directory'",
        "garbage for every typed flag of every subcommand (generated from the parser, 7 values "
        "each); bad flags and values give one line and exit 2 before any work; output paths "
        "checked first",
    ),
]


def run_group(selector: str) -> tuple[int, int, float]:
    with tempfile.TemporaryDirectory() as d:
        xml = Path(d) / "junit.xml"
        cmd = f"{sys.executable} -m pytest -q -p no:cacheprovider --junitxml={xml} {selector}"
        subprocess.run(cmd, shell=True, cwd=ROOT, capture_output=True, text=True)
        if not xml.exists():
            return 0, 0, 0.0
        suites = ET.parse(xml).getroot()
        tried = passed = 0
        seconds = 0.0
        for case in suites.iter("testcase"):
            if case.find("skipped") is not None:
                continue
            tried += 1
            seconds += float(case.get("time", 0.0))
            if case.find("failure") is None and case.find("error") is None:
                passed += 1
        return tried, passed, seconds


def main() -> int:
    rows = []
    for name, selector, what in GROUPS:
        tried, passed, seconds = run_group(selector)
        print(f"{name}: {passed}/{tried} in {seconds:.0f} s", flush=True)
        rows.append((name, selector, what, tried, passed, seconds))
    lines = [
        "# Reliability",
        "",
        "Fault, fuzz and bad-input tests, group by group (regenerate: `make reliability`, "
        f"last run {dt.date.today().isoformat()}). Tried = test cases run (a parametrised "
        "case counts once; the scenario fuzz tries six values per key in each case).",
        "",
        "| group | command (`pytest ...`) | what it checks | tried | passed | time (s) |",
        "|---|---|---|---:|---:|---:|",
    ]
    for name, selector, what, tried, passed, seconds in rows:
        lines.append(f"| {name} | `{selector}` | {what} | {tried} | {passed} | {seconds:.0f} |")
    (ROOT / "RELIABILITY.md").write_text("\n".join(lines) + "\n")
    print("wrote RELIABILITY.md")
    return 0 if all(r[3] == r[4] and r[3] > 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

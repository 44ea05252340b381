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

#: (group, the deliverables of the issue "Reliability, second round" it covers, pytest
#: selector, what it checks). Every deliverable D1-D8 has a group; D9 is this file.
GROUPS = [
    (
        "Tests that hold on any x86-64 CPU",
        "D1",
        "tests/test_mnmm_fast.py::test_path_times_equal_plan_path "
        "tests/test_irm.py::test_irm_killed_in_the_build_and_at_its_end_then_rerun_builds_the_same_map",
        "the two formerly flaky tests: path times equal within a tolerance from an error "
        "analysis; kills synchronised on the child's own progress (inside the build and at its "
        "end by construction, no random sleeps); see the load run in the notes",
    ),
    (
        "Browser set-up",
        "D2",
        "tests/test_ci_setup.py -k browser",
        "without chromium the browser tests are skipped with the command that installs it; "
        "under CI=true they fail",
    ),
    (
        "Ray only with its token",
        "D3",
        "tests/test_ray.py",
        "a local cluster listens on loopback and refuses a client without the token; "
        "RAY_AUTH_MODE=disabled and an older Ray refused in one line before anything starts; "
        "--workers capped at min(requested, work items, CPUs) with one note; no more actors or "
        "trial CPUs than the cluster has",
    ),
    (
        "Policy files cannot run code; every loader checked",
        "D4",
        "tests/test_policy_io.py "
        "tests/test_training_faults.py::"
        "test_damaged_bpnet_metadata_is_a_checkpoint_error_naming_the_file "
        "tests/test_irm.py::test_damaged_cache_metadata_is_an_irm_cache_error_and_rebuilt",
        "tensors-only policy files, one SHA-256 over policy.json and policy.pt (edited bounds "
        "or log_std_init refused), spaces checked against the layer environment (ours, HRL, "
        "--lower-from), a crafted pickle never runs, SB3 zips only when the run recorded their "
        "SHA-256 or with --trust-pickle; damaged BP-Net and IRM metadata are the project's own "
        "errors (IRM: rebuilt)",
    ),
    (
        "ONNX export",
        "D4",
        "tests/test_onnx_export.py",
        "onnxruntime's actions equal torch's to 1e-5 (10k observations per layer, 2 policies), "
        "the composite glue, a missing policy",
    ),
    (
        "Crash-proof training; resume notices a changed scenario",
        "D5, D6",
        "-m '' tests/test_rl_training.py -k 'sigterm or sigkill or refuses or damaged or resume "
        "or corrupt or missing or extend'",
        "SIGTERM writes a checkpoint and resume finishes the layer; kill -9 at a random "
        "instant, then resume finishes with every step; a truncated checkpoint is "
        "skipped for the older one; resume refuses another seed, budget, worker count or "
        "scenario (naming the first differing key); damaged curve and BP-Net files; frozen "
        "layers unchanged across a resume; --extend continues a finished layer",
    ),
    (
        "One stop handler, no orphans",
        "D6",
        "tests/test_training_faults.py -k 'killed or sigterm or capped'",
        "SIGTERM in BP-Net's data collection or fit exits 130 in one line with nothing of "
        "BP-Net written; BP-Net's and the IRM's worker processes and the resource tracker end "
        "when their parent is killed with SIGKILL",
    ),
    (
        "Crash-proof IRM build",
        "D1, D4, D6",
        "tests/test_irm.py -k 'killed or corrupt or stale or interrupted or unwritable or midway'",
        "kill -TERM / -KILL inside the build and at its end, then a re-run writes the map of "
        "an uninterrupted run (array for array), TERM exits 130 in one line with no worker "
        "left; corrupt, stale and unwritable caches; a save killed midway",
    ),
    (
        "Scenario values",
        "D7",
        "tests/test_fuzz_scenario.py tests/test_config.py",
        "every numeric key set to NaN, ±inf, -1, 0, 1e12 through `evaluate --episodes 1`: a "
        "one-line error naming the key and its range, or a run of a few seconds; unknown keys, "
        "files, names",
    ),
    (
        "Training values",
        "D7",
        "tests/test_training_faults.py -k 'range or impossible or config_minimum or samples_0'",
        "every TrainConfig field within its range by the scenario's range check (bounds held, "
        "one step outside refused, fractions, bools and strings refused for integers), "
        "BP-Net sizes refused before any training",
    ),
    (
        "CLI inputs and outputs",
        "D7, D8",
        "tests/test_fuzz_cli.py tests/test_cli.py tests/test_evaluation.py tests/test_recording.py "
        "-k 'garbage or cover or error or bad or refuse or duplicate or unknown or out or "
        "directory'",
        "garbage for every typed flag of every subcommand (generated from the parser, 7 values "
        "each); bad flags and values give one line and exit 2 before any work; output paths "
        "(--out, --html, --png) checked first, writability by writing (root passes os.access)",
    ),
    (
        "Minor points",
        "D8",
        "tests/test_cli.py tests/test_training_faults.py tests/test_policy_io.py -k "
        "'outside_its_range or empty_method_list or invalid_host or malformed_learning or "
        "lower_from or identical_policies'",
        "--methods '' is an error; huge --base-pose / --noise out of range; --host names what "
        "is wrong; --lower-from a file or a folder of zips says what to do (no --trust-pickle "
        "hint for train); report --learning with a malformed curve.csv fails first; identical "
        "policies give identical policy.pt bytes",
    ),
    (
        "Meshcat on this machine only",
        "",
        "tests/test_meshcat.py tests/test_static_meshcat.py",
        "listens on loopback only (from /proc/net/tcp), --host opens it with a warning, busy "
        "port and out-of-range ports are errors; --html starts no server and writes Drake's "
        "page message for message",
    ),
]

#: Checks too long for ``make reliability``, with their command and result (rerun by hand).
NOTES = [
    "D1 under load (2026-12-17): `pytest -q -p no:cacheprovider -n 2 "
    "tests/test_mnmm_fast.py::test_path_times_equal_plan_path "
    "tests/test_irm.py::test_irm_killed_in_the_build_and_at_its_end_then_rerun_builds_the_same_map`"
    " (the path-time test and the kill test with SIGTERM and SIGKILL) run 10 times in a row "
    "while two `python -c 'while True: pass'` processes loaded both cores of the 2-core "
    "machine: 10 of 10 runs passed (98 to 177 s each, 24 min in all; the machine was also "
    "shared with other work). A second series of 10 the same day (the same command and "
    "loaders, with a training run and an evaluation on the same cores as well): 10 of 10 "
    "passed (43 to 53 s each). 20 of 20 in all.",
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
    for name, deliverables, selector, what in GROUPS:
        tried, passed, seconds = run_group(selector)
        print(f"{name}: {passed}/{tried} in {seconds:.0f} s", flush=True)
        rows.append((name, deliverables, selector, what, tried, passed, seconds))
    lines = [
        "# Reliability",
        "",
        "Fault, fuzz and bad-input tests, group by group (regenerate: `make reliability`, "
        f"last run {dt.date.today().isoformat()}). Tried = test cases run (a parametrised "
        "case counts once; the scenario fuzz tries six values per key in each case). The issue 21 "
        'column names the deliverables of the issue "Reliability, second round" a group '
        "covers; the notes hold the checks too long to run here.",
        "",
        "| group | issue 21 | command (`pytest ...`) | what it checks | tried | passed "
        "| time (s) |",
        "|---|---|---|---|---:|---:|---:|",
    ]
    for name, deliverables, selector, what, tried, passed, seconds in rows:
        lines.append(
            f"| {name} | {deliverables} | `{selector}` | {what} | {tried} | {passed} | "
            f"{seconds:.0f} |"
        )
    lines += ["", "## Notes", "", *(f"- {note}" for note in NOTES)]
    (ROOT / "RELIABILITY.md").write_text("\n".join(lines) + "\n")
    print("wrote RELIABILITY.md")
    return 0 if all(r[4] == r[5] and r[4] > 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

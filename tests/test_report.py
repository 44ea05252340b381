"""``drake-mm report``: every section and figure, verdicts computed from the numbers, and the
noise scale 0 equal to ground truth."""

import copy
import csv
import json
import re

from drake_mm.cli import main
from rl.repro.report import CLAIMS, MNMM_RULE_STEPS, OURS_RULE_STEPS, SIM2SIM_RUNS, judge


def test_quick_report_has_every_section_figure_and_claim(tmp_path):
    out = tmp_path / "report"
    assert main(["report", "--quick", "--quiet", "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    for heading in ("## Table I", "## Fig. 5", "## Fig. 6", "## Fig. 7", "## Noise study",
                    "## What each execution rule adds", "## Sim-to-sim",
                    "## What holds and what does not"):  # fmt: skip
        assert heading in text
    pngs = re.findall(r"!\[[^]]*\]\(([^)]+\.png)\)", text)
    assert {"fig5.png", "fig6/fig6.png", "fig7.png", "noise_study.png"} <= set(pngs)
    for png in pngs:
        assert (out / png).stat().st_size > 10_000, png
    for folder in ("table1", "fig7_none", "fig7_paper", "noise_0_replan", "noise_4_noreplan",
                   "attribution/none", "attribution/grasp_check+final_servo",
                   "sim2sim/stepped", "sim2sim/simulator"):  # fmt: skip
        assert (out / folder / "summary.json").exists() and (out / folder / "episodes.csv").exists()
    claims = json.loads((out / "numbers.json").read_text())["claims"]
    assert len(claims) == len(CLAIMS)
    for c in CLAIMS:
        assert c.quote in text
    assert "| BOUND |" in text and "33.95" in text  # the paper's PBP total beside ours
    # Attribution: every rule step of both methods, the step without rules changing nothing.
    attribution = json.loads((out / "numbers.json").read_text())["numbers"]["attribution"]
    assert [r["rules"] for r in attribution["ours"]] == [list(s) for s in OURS_RULE_STEPS]
    assert [r["rules"] for r in attribution["mnmm-servo"]] == [list(s) for s in MNMM_RULE_STEPS]
    for rows in attribution.values():
        assert rows[0]["paired_delta"] in (0.0, None)
    # Sim-to-sim: every Table I method with a controller, in the three runs of the same scene.
    from drake_mm.sim.controllers import controllers

    numbers = json.loads((out / "numbers.json").read_text())["numbers"]
    sim = numbers["sim2sim"]
    assert set(sim["methods"]) == set(numbers["table"]) & set(controllers())
    assert {"ours", "mnmm", "pbp"} <= set(sim["methods"])
    for e in sim["methods"].values():
        assert e["scenes"] == 1 and set(SIM2SIM_RUNS) <= set(e)
    for label in SIM2SIM_RUNS:
        assert sorted(sim["time_order"][label]) == sorted(sim["methods"])
        assert f"* by total time, {label}: " in text
    with open(out / "sim2sim" / "simulator" / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["scene"] for r in rows} == {"0"} and all(r["sim_time"] for r in rows)


def _numbers() -> dict:
    row = {"success": 1.0, "total": 20.0}
    return {
        "table": {m: dict(row, total=t) for m, t in
                  (("ours", 20.0), ("ours-nocheck", 24.0), ("pbp", 30.0), ("mdi", 29.0),
                   ("mni", 31.0), ("mnmm", 25.0), ("mnmm-servo", 24.5), ("pbp-servo", 29.0))},
        "fig7": {"none": {"pbp": dict(row), "ours": dict(row, total=22.0),
                          "mnmm": dict(row, total=21.0)},
                 "paper": {"pbp": dict(row), "ours": dict(row), "mnmm": dict(row, success=0.2)}},
        "learning": {"hrl": {"final_success_mean": 0.0, "max_success": 0.0, "seeds_finished": 5},
                     "cl": {"final_success_mean": 0.0, "max_success": 0.0, "seeds_finished": 5,
                            "stage1_final_success_mean": 0.9},
                     "ours": {"final_success_mean": 0.9, "max_success": 1.0, "seeds_finished": 5}},
        "fig6": {"with": 0.1, "without": 0.3},
    }  # fmt: skip


def test_every_verdict_follows_its_numbers():
    base = _numbers()
    verdicts = {c["quote"]: c["verdict"] for c in judge(base)}
    assert set(verdicts.values()) == {"held"}, verdicts
    flips = [
        (("table", "ours", "total"), 24.8),  # below MNMM, not below MNMM with the rules
        (("table", "ours-nocheck", "total"), 26.0),
        (("learning", "hrl", "max_success"), 0.1),
        (("learning", "cl", "stage1_final_success_mean"), 0.5),
        (("learning", "ours", "final_success_mean"), 0.0),
        (("learning", "hrl", "final_success_mean"), 0.2),
        (("learning", "cl", "final_success_mean"), 0.2),
        (("fig6", "with"), 0.5),
        (("fig7", "paper", "pbp", "success"), 0.5),
        (("fig7", "none", "ours", "success"), 0.99),
        (("fig7", "none", "mnmm", "total"), 23.0),
        (("fig7", "paper", "mnmm", "success"), 0.9),
    ]
    flipped = set()
    for keys, value in flips:
        n = copy.deepcopy(base)
        d = n
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
        changed = [c["quote"] for c in judge(n) if c["verdict"] == "not held"]
        assert len(changed) >= 1, keys
        flipped.update(changed)
    assert flipped == set(verdicts)  # every claim can fail
    empty = {c["verdict"] for c in judge({})}
    assert empty == {"not measured"}


def test_much_closer_needs_a_margin_not_just_a_smaller_distance():
    quote = next(c.quote for c in CLAIMS if "much" in c.quote and "closer" in c.quote)
    n = _numbers()
    n["fig6"] = {"with": 0.637, "without": 0.666}  # 4 % closer: smaller, but not "much"
    assert {c["quote"]: c["verdict"] for c in judge(n)}[quote] == "not held"
    n["fig6"] = {"with": 0.54, "without": 1.04}
    assert {c["quote"]: c["verdict"] for c in judge(n)}[quote] == "held"


def test_noise_scale_zero_equals_ground_truth_row_for_row(tmp_path):
    common = ["evaluate", "--methods", "ours,mnmm,mdi", "--episodes", "3", "--seed", "4", "--quiet"]
    assert main([*common, "--noise", "0", "--out", str(tmp_path / "zero")]) == 0
    assert main([*common, "--noise", "none", "--out", str(tmp_path / "none")]) == 0

    def rows(d):
        with open(d / "episodes.csv") as f:
            reader = csv.DictReader(f)
            return [{k: v for k, v in r.items() if k != "plan_compute_s"} for r in reader]

    assert rows(tmp_path / "zero") == rows(tmp_path / "none")


def test_the_ground_truth_claim_covers_the_papers_fig7_methods_only():
    quote = next(c.quote for c in CLAIMS if c.quote.startswith("all the other methods"))
    n = _numbers()
    # HRL, CL and the ours-nocheck ablation are not among the paper's "all the other methods".
    for m in ("hrl", "cl", "ours-nocheck", "ours-eager"):
        n["fig7"]["none"][m] = {"success": 0.0, "total": None}
    assert {c["quote"]: c["verdict"] for c in judge(n)}[quote] == "held"
    n["fig7"]["none"]["ours-3j"] = {"success": 0.995, "total": 29.0}  # the paper's own Ours
    assert {c["quote"]: c["verdict"] for c in judge(n)}[quote] == "not held"


def test_the_sim2sim_correction_is_the_scenario_text_the_report_prints():
    from drake_mm.config import Scenario, load_scenario
    from rl.repro.report import SIM2SIM_CORRECTION, corrected_scenario

    assert corrected_scenario(Scenario()) == load_scenario(scenario_text=SIM2SIM_CORRECTION)

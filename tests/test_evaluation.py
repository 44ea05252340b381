"""The shared evaluation harness: paired scenes, outputs, determinism, errors."""

import csv
import json

import pytest

from drake_mm.cli import main
from drake_mm.config import Scenario
from drake_mm.evaluation import EvaluationConfig, check_methods, evaluate


def _without_timing(summary: dict) -> dict:
    for m in summary["methods"].values():
        m.pop("plan_compute_s")
    return summary


def test_same_seed_same_outputs(tmp_path, irm):
    cfg = EvaluationConfig(["pbp", "mdi", "mni", "mnmm"], episodes=6, seed=3, workers=1)
    a = evaluate(cfg, Scenario(), tmp_path / "a", progress=False)
    b = evaluate(cfg, Scenario(), tmp_path / "b", progress=False)
    assert _without_timing(a) == _without_timing(b)
    ja = json.loads((tmp_path / "a" / "summary.json").read_text())
    jb = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert _without_timing(ja) == _without_timing(jb)

    def rows(d):
        with open(d / "episodes.csv") as f:
            return [
                {k: v for k, v in r.items() if k != "plan_compute_s"} for r in csv.DictReader(f)
            ]

    assert rows(tmp_path / "a") == rows(tmp_path / "b")
    # A different seed gives different scenes.
    c = evaluate(EvaluationConfig(["pbp"], 6, seed=4), Scenario(), None, progress=False)
    assert c["methods"]["pbp"]["nav_time"] != a["methods"]["pbp"]["nav_time"]


def test_parallel_workers_give_the_same_numbers(irm):
    cfg1 = EvaluationConfig(["mdi", "mni"], episodes=6, seed=8, workers=1)
    cfg2 = EvaluationConfig(["mdi", "mni"], episodes=6, seed=8, workers=2)
    a = evaluate(cfg1, Scenario(), None, progress=False)
    b = evaluate(cfg2, Scenario(), None, progress=False)
    assert _without_timing(a) == _without_timing(b)


def test_summary_schema_and_paired_rows(tmp_path, irm):
    out = tmp_path / "ev"
    rc = main(
        [
            "evaluate",
            "--methods",
            "pbp,mdi",
            "--episodes",
            "4",
            "--seed",
            "1",
            "--noise",
            "none",
            "--no-replan",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["config"]["noise"] == "none" and s["config"]["replan"] is False
    for m in ("pbp", "mdi"):
        d = s["methods"][m]
        assert d["episodes"] == 4 and 0.0 <= d["success_rate"] <= 1.0
        for key in ("nav_time", "manip_time", "total_time"):
            assert set(d[key]) == {"mean", "std"}
        assert d["replans"]["mean"] == 0.0
        assert d["plan_compute_s"]["mean"] >= 0.0
    with open(out / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8
    # Paired: both methods ran on the same scene indices.
    assert sorted(r["scene"] for r in rows if r["method"] == "pbp") == sorted(
        r["scene"] for r in rows if r["method"] == "mdi"
    )
    table = (out / "table.md").read_text()
    assert "| PBP |" in table and "| MDI |" in table and "Success rate" in table


def test_unknown_method_is_a_clear_error(capsys):
    with pytest.raises(ValueError, match="known: pbp, mdi, mni, mnmm"):
        check_methods(["pbp", "ours2"])
    rc = main(["evaluate", "--methods", "pbp,nope", "--episodes", "2", "--out", "/tmp/x"])
    assert rc == 2 and "nope" in capsys.readouterr().err


def test_ours_runs_in_the_harness_with_workers(tmp_path):
    cfg = EvaluationConfig(["ours", "pbp"], episodes=4, seed=2, workers=2)
    a = evaluate(cfg, Scenario(), tmp_path / "w2", progress=False)
    b = evaluate(
        EvaluationConfig(["ours", "pbp"], 4, 2, workers=1), Scenario(), None, progress=False
    )
    assert _without_timing(a) == _without_timing(b)
    assert a["methods"]["ours"]["episodes"] == 4


def test_missing_policy_is_a_clear_error_before_any_work(tmp_path, capsys):
    rc = main(
        [
            "evaluate",
            "--methods",
            "ours",
            "--episodes",
            "2",
            "--policy",
            str(tmp_path / "none"),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "policy checkpoint missing" in err and "layer1" in err
    assert not (tmp_path / "o").exists()

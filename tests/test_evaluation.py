"""The shared evaluation harness: paired scenes, outputs, determinism, errors."""

import csv
import json
import re

import pytest

from drake_mm.cli import main
from drake_mm.config import Scenario
from drake_mm.evaluation import EvaluationConfig, check_methods, evaluate, known_methods
from drake_mm.methods import MethodContext, MethodSpec, register_method, unregister_method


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


def test_unknown_method_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(
        ValueError, match="registered: ours, ours-3j, ours-nocheck, ours-eager, pbp, mdi, mni, mnmm"
    ):
        check_methods(["pbp", "ours2"])
    rc = main(
        ["evaluate", "--methods", "pbp,nope", "--episodes", "2", "--out", str(tmp_path / "out")]
    )
    assert rc == 2 and "nope" in capsys.readouterr().err
    with pytest.raises(ValueError, match="more than once: pbp"):
        check_methods(["pbp", "mdi", "PBP"])


def test_list_methods_prints_every_registered_method(capsys):
    assert main(["evaluate", "--list-methods"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [ln.split()[0] for ln in lines]
    assert names == [
        *("ours", "ours-3j", "ours-nocheck", "ours-eager", "pbp", "mdi", "mni", "mnmm"),
        *("mnmm-servo", "pbp-servo", "mni-servo", "hrl", "cl", "BOUND"),
    ]
    assert all(len(ln.split()) > 2 for ln in lines)  # a description on every line


class _StandStill:
    """A method that grasps where it starts (it never succeeds: the start is 2.5-3 m away)."""

    def __init__(self, mc: MethodContext):
        self.scenario = mc.scenario

    def run(self, scene) -> dict:
        x, y, th = scene.base_pose
        return {
            "method": "stand-still",
            "scene": scene.index,
            "success": 0,
            "failure": "no IK solution for the true object pose",
            "nav_time": 0.0,
            "manip_time": float("nan"),
            "total_time": float("nan"),
            "replans": 0,
            "steps": 0,
            "plan_compute_s": 0.0,
            "ik_true": 0,
            "final_x": x,
            "final_y": y,
            "final_theta": th,
        }


def test_a_method_registered_here_runs_through_the_harness_unchanged(tmp_path, capsys):
    spec = register_method(MethodSpec("stand-still", "grasps at the start pose", _StandStill))
    try:
        assert "stand-still" in known_methods()
        assert main(["evaluate", "--list-methods"]) == 0
        assert "stand-still" in capsys.readouterr().out
        s = evaluate(
            EvaluationConfig(["stand-still", "pbp"], 3, 1), Scenario(), tmp_path, progress=False
        )
        assert s["methods"]["stand-still"]["episodes"] == 3
        assert s["methods"]["stand-still"]["success_rate"] == 0.0
        assert "| STAND-STILL |" in (tmp_path / "table.md").read_text()
        with pytest.raises(ValueError, match="takes no policy"):
            evaluate(
                EvaluationConfig(["stand-still"], 1, 1, policies={"stand-still": "x"}),
                Scenario(),
            )
    finally:
        unregister_method(spec.name)
    assert "stand-still" not in known_methods()


def test_policy_flags_name_their_method(tmp_path, capsys):
    from drake_mm.cli import _policy_flags

    assert _policy_flags(["a/b", "ours-3j=c"]) == {"ours": "a/b", "ours-3j": "c"}
    rc = main(
        [
            "evaluate",
            "--methods",
            "pbp",
            "--episodes",
            "1",
            "--policy",
            "ours-3j=x",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert rc == 2 and "not among --methods" in capsys.readouterr().err
    rc = main(
        [
            "evaluate",
            "--methods",
            "ours-3j",
            "--episodes",
            "1",
            "--policy",
            "ours-3j=results/policy",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert rc == 2 and "needs a 3-joint policy" in capsys.readouterr().err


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
    assert rc == 2 and "policy folder not found" in err and "none" in err
    assert not (tmp_path / "o").exists()


def test_progress_in_a_log_is_plain_lines_with_an_eta(irm, capsys):
    cfg = EvaluationConfig(["pbp", "mdi"], episodes=5, seed=3, workers=1)
    evaluate(cfg, Scenario(), None, progress=True)  # pytest's stderr is not a terminal
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b" not in err  # no bars: they are cursor codes in a log
    lines = [ln for ln in err.splitlines() if ln.startswith("evaluate pbp,mdi:")]
    assert len(lines) == 10  # one per tenth of the 10 episodes
    assert lines[-1].startswith("evaluate pbp,mdi: 10/10 episodes (100 %),")
    assert all(re.search(r"\d+:\d\d elapsed, ETA \d+:\d\d$", ln) for ln in lines)


def test_check_out_dir_tries_writing_instead_of_asking_os_access(tmp_path):
    """``os.access`` says yes to root for folders where nothing can be created (``/proc``):
    ``evaluate(out=...)``, ``report`` and ``fig6`` passed the check and failed after the work
    before; the check now creates (and removes) a file there, and leaves nothing elsewhere."""
    from pathlib import Path

    from drake_mm.evaluation import check_out_dir

    with pytest.raises(PermissionError, match=r"/proc/drake-mm-out cannot be written \(/proc "):
        check_out_dir(Path("/proc/drake-mm-out"))
    target = tmp_path / "a" / "b"
    assert check_out_dir(target) == target
    assert list(tmp_path.iterdir()) == []  # nothing created, no probe left behind
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError, match="is not a folder"):
        check_out_dir(tmp_path / "file" / "out")


def test_the_method_contract_is_declared_not_guessed(tmp_path, monkeypatch):
    """Recordable / ShowsIrm are protocols the methods satisfy (no hasattr), a bare --policy
    belongs to the method whose spec claims it, one available_methods(), and an evaluation
    loads each policy folder once in its process (the check's load is the run's)."""
    from drake_mm.methods import (
        Recordable,
        ShowsIrm,
        available_methods,
        bare_policy_method,
        get_method,
        registered_methods,
    )
    from rl import policy as policy_module

    sc = Scenario()
    ours = get_method("ours").build(MethodContext(scenario=sc))
    mnmm = get_method("mnmm").build(MethodContext(scenario=sc))
    assert isinstance(ours, Recordable) and not isinstance(ours, ShowsIrm)
    assert isinstance(mnmm, Recordable) and isinstance(mnmm, ShowsIrm)
    assert not isinstance(_StandStill(MethodContext(scenario=sc)), Recordable)
    assert bare_policy_method() == "ours"
    assert [n for n, s in registered_methods().items() if s.bare_policy] == ["ours"]
    ok, skipped = available_methods(sc)
    assert {"ours", "mnmm", "mnmm-servo"} <= set(ok) and set(ok) | set(skipped) == set(
        registered_methods()
    )
    with pytest.raises(TypeError):
        MethodContext(sc)  # keywords only: a positional context cannot be misread

    loads = []
    real = policy_module.LayeredPolicy.__init__

    def counting(self, folder, *a, **k):
        loads.append(str(folder))
        real(self, folder, *a, **k)

    monkeypatch.setattr(policy_module.LayeredPolicy, "__init__", counting)
    rc = main(
        ["evaluate", "--methods", "ours,ours-nocheck,ours-eager", "--episodes", "1",
         "--workers", "1", "--quiet", "--out", str(tmp_path / "e")]
    )  # fmt: skip
    assert rc == 0 and len(loads) == 1, loads

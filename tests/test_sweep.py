"""Sweeps on Ray (and without), and the evaluation on Ray: same numbers on every engine."""

import csv
import json

import pytest

from drake_mm.cli import main

TINY = [
    "--steps-per-layer",
    "100",
    "--learning-starts",
    "60",
    "--eval-every",
    "100",
    "--eval-episodes",
    "2",
    "--checkpoint-every",
    "100",
]


@pytest.fixture(scope="module")
def ray_session():
    from drake_mm.distributed import start_ray

    ray = start_ray(num_cpus=2)
    yield ray
    ray.shutdown()


def _curve(path):
    with open(path) as f:
        return [
            (r["stage"], r["global_steps"], r["success"], r["return"]) for r in csv.DictReader(f)
        ]


def test_sweep_on_ray_finishes_skips_resumes_and_equals_local(ray_session, tmp_path, capsys):
    on_ray, local = tmp_path / "ray", tmp_path / "local"
    args = ["sweep", "--methods", "hrl", "--seeds", "0-1", *TINY]
    assert main([*args, "--engine", "ray", "--out", str(on_ray)]) == 0
    rec = json.loads((on_ray / "sweep.json").read_text())
    assert {t["status"] for t in rec["trials"].values()} == {"ok"}
    assert set(rec["final_success"]["hrl"]) == {"0", "1"}
    rows = list(csv.DictReader(open(on_ray / "curves.csv")))
    assert {r["seeds"] for r in rows} == {"2"} and rows[-1]["global_steps"] == "300"
    assert (on_ray / "fig5.png").stat().st_size > 10_000
    # Run again: both trials are skipped.
    capsys.readouterr()
    assert main([*args, "--engine", "ray", "--out", str(on_ray)]) == 0
    out = capsys.readouterr().out
    assert out.count("finished before; skipped") == 2
    # The same trial without Ray: the same curve.
    local_args = ["sweep", "--methods", "hrl", "--seeds", "1", *TINY, "--engine", "local"]
    assert main([*local_args, "--out", str(local)]) == 0
    assert _curve(on_ray / "hrl" / "seed1" / "curve.csv") == _curve(
        local / "hrl" / "seed1" / "curve.csv"
    )
    # An interrupted trial (its last checkpoints and done.json gone) resumes and finishes.
    trial = local / "hrl" / "seed1"
    (trial / "hrl" / "done.json").unlink()
    for f in (trial / "hrl" / "checkpoints").iterdir():
        if "_300_" in f.name:
            f.unlink()
    assert main([*local_args, "--out", str(local)]) == 0
    log = (trial / "train.log").read_text()
    assert "resuming from its checkpoint at step 200" in log
    assert json.loads((trial / "hrl" / "done.json").read_text())["steps"] == 300
    assert _curve(trial / "curve.csv") == _curve(on_ray / "hrl" / "seed1" / "curve.csv")


def test_a_failed_trial_is_reported_and_the_others_finish(tmp_path, capsys):
    (tmp_path / "cl").mkdir()
    (tmp_path / "cl" / "seed0").write_text("not a folder")
    rc = main(
        [
            "sweep",
            "--methods",
            "hrl,cl",
            "--seeds",
            "0",
            *TINY,
            "--engine",
            "local",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 1
    rec = json.loads((tmp_path / "sweep.json").read_text())
    assert rec["trials"]["hrl/seed0"]["status"] == "ok"
    assert rec["trials"]["cl/seed0"]["status"] == "failed"
    assert "seed0" in rec["trials"]["cl/seed0"]["error"]
    assert "cl/seed0" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--methods", "mnmm"], "--methods takes"),
        (["--methods", "hrl,hrl"], "twice"),
        (["--seeds", "4-2"], "backwards"),
        (["--seeds", "x"], "--seeds must look like"),
        (["--engine", "spark"], "--engine must be one of"),
        (["--engine", "local", "--address", "auto"], "add --engine ray"),
        (["--cpus-per-trial", "0"], "--cpus-per-trial"),
        (["--steps-per-layer", "0"], "positive"),
    ],
)
def test_bad_sweep_input_is_one_line_before_any_trial(tmp_path, capsys, argv, message):
    assert main(["sweep", *argv, "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "s").exists()


def test_evaluate_on_ray_equals_local_row_for_row(ray_session, tmp_path):
    common = ["evaluate", "--methods", "pbp,mnmm", "--episodes", "6", "--seed", "3", "--quiet"]
    assert main([*common, "--out", str(tmp_path / "local")]) == 0
    assert main([*common, "--workers", "2", "--engine", "ray", "--out", str(tmp_path / "ray")]) == 0

    def rows(d):
        with open(d / "episodes.csv") as f:
            return [
                {k: v for k, v in r.items() if k != "plan_compute_s"} for r in csv.DictReader(f)
            ]

    assert rows(tmp_path / "ray") == rows(tmp_path / "local")
    assert len(rows(tmp_path / "local")) == 12


def test_collect_only_runs_nothing_and_writes_what_exists(tmp_path):
    args = ["sweep", "--methods", "hrl", "--seeds", "0", *TINY, "--engine", "local"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    (tmp_path / "curves.csv").unlink()
    collect = ["sweep", "--methods", "hrl", "--seeds", "0-1", *TINY, "--collect-only"]
    assert main([*collect, "--out", str(tmp_path)]) == 0
    rec = json.loads((tmp_path / "sweep.json").read_text())
    assert rec["trials"]["hrl/seed0"]["status"] == "done before"
    assert rec["trials"]["hrl/seed1"]["status"] == "not finished"
    assert not (tmp_path / "hrl" / "seed1").exists()
    assert (tmp_path / "curves.csv").exists() and (tmp_path / "fig5.png").exists()

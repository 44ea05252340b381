"""Faults of a training run (issue 21): BP-Net's stop, worker pools that die with their parent,
impossible BP-Net sizes, damaged BP-Net metadata, and ``--lower-from`` folders that are no run.

The signal tests synchronise on what the child itself writes (a marker file per worker, a
progress line), never on a sleep: each signal lands inside the work by construction."""

import dataclasses as dc
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from drake_mm.cli import main
from rl.errors import CheckpointError
from rl.learn.config import TrainConfig

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}


# -- helpers ---------------------------------------------------------------------------------
def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, waiting for a reaper, has ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_until(condition, what: str, proc: subprocess.Popen, timeout: float = 180.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"the child ended (status {proc.returncode}) before {what}")
        assert time.monotonic() < deadline, f"no {what} within {timeout} s"
        time.sleep(0.05)


def _assert_gone(pids: list[int], what: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    try:
        while any(_alive(p) for p in pids):
            assert time.monotonic() < deadline, (
                f"{what} {[p for p in pids if _alive(p)]} outlived their parent's SIGKILL"
            )
            time.sleep(0.05)
    finally:  # never leave orphans behind, even when the test fails
        for p in pids:
            if _alive(p):
                os.kill(p, signal.SIGKILL)


class _Stderr:
    """A child's stderr, read as it comes (a thread): ``text`` so far."""

    def __init__(self, proc: subprocess.Popen):
        self._chunks: list[bytes] = []
        self._thread = threading.Thread(target=self._read, args=(proc.stderr,), daemon=True)
        self._thread.start()

    def _read(self, pipe) -> None:
        while chunk := os.read(pipe.fileno(), 65536):
            self._chunks.append(chunk)

    @property
    def text(self) -> str:
        return b"".join(self._chunks).decode(errors="replace")

    def all(self) -> str:
        """Everything, once the child has ended."""
        self._thread.join(timeout=30)
        return self.text


def _markers(folder: Path) -> list[int]:
    return [int(p.name.split("-")[1]) for p in folder.glob("worker-*")]


# -- worker pools die with their parent --------------------------------------------------------
BPNET_CHILD = '''
import dataclasses, os, sys, time
from pathlib import Path

import numpy as np

from rl.bpnet import collect_pairs_parallel


class Env:
    """Episodes of one step that never grasp (the collection never ends)."""

    arm_joints = (0,) * 6

    def reset(self, seed=None):
        return np.zeros(8), {}

    def step(self, action):
        time.sleep(0.01)
        return np.zeros(8), 0.0, False, True, {"success": False}


@dataclasses.dataclass(frozen=True)
class Source:
    marks: str

    def build(self):
        Path(self.marks, f"worker-{os.getpid()}").touch()
        return Env(), (lambda o: np.zeros(2)), (lambda o: np.zeros(1))


if __name__ == "__main__":
    collect_pairs_parallel(Source(sys.argv[1]), 10**9, 0, workers=2, progress=False, block=5)
'''


def test_bpnet_data_workers_and_resource_tracker_end_when_their_parent_is_killed(tmp_path):
    """Failed before: after SIGKILL of the collecting process its two workers (and the
    resource tracker, whose pipe they hold) stayed, blocked on the task queue for ever."""
    script = tmp_path / "collect.py"
    script.write_text(BPNET_CHILD)
    marks = tmp_path / "marks"
    marks.mkdir()
    proc = subprocess.Popen(
        [sys.executable, str(script), str(marks)],
        cwd=REPO,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=(tmp_path / "stderr.txt").open("w"),
    )
    try:
        _wait_until(lambda: len(_markers(marks)) == 2, "two built workers", proc)
        pids = _children(proc.pid)
        assert set(_markers(marks)) <= set(pids) and len(pids) >= 3  # + the resource tracker
    finally:
        proc.kill()
        proc.wait()
    _assert_gone(pids, "BP-Net's data workers / resource tracker")


IRM_CHILD = """
import sys
import time

import drake_mm.irm as irm
from drake_mm.config import IrmConfig, Scenario

s = Scenario()
s.irm = IrmConfig(position_step=0.3, yaw_step_deg=90.0, cache_dir=sys.argv[1], workers=2)
CHUNK = len(irm.grid_poses(s.irm)) // 2 + 1  # two chunks, the second one smaller
_real = irm._build_chunk


def _slow_last(station, poses):  # module level: the spawned workers run this file too
    if len(poses) < CHUNK:
        time.sleep(300)  # the last chunk is still under way when the parent is killed
    return _real(station, poses)


irm._build_chunk = _slow_last

if __name__ == "__main__":
    irm.build_irm(s, progress=True, chunk=CHUNK)
"""


def test_irm_build_workers_end_when_their_parent_is_killed(tmp_path):
    """Failed before: killed at the end of a build (the last chunk under way, the other
    worker waiting for work that never comes), the pool's workers outlived the parent."""
    import re

    script = tmp_path / "build.py"
    script.write_text(IRM_CHILD)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path)],
        cwd=REPO,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    stderr = _Stderr(proc)
    try:  # the first chunk's result is in: its worker now waits for work, the other one works
        _wait_until(lambda: re.search(r"\| [1-9]\d*/\d+ \[", stderr.text), "IRM progress", proc)
        pids = _children(proc.pid)
        assert len(pids) >= 2, pids  # the workers (and the resource tracker)
    finally:
        proc.kill()
        proc.wait()
    _assert_gone(pids, "IRM build workers / resource tracker")


def test_irm_workers_are_capped_by_the_work_items(capsys):
    """Failed before: build_irm started every process asked for, also with one chunk."""
    from drake_mm.config import IrmConfig, Scenario
    from optimization.irm import build_irm

    s = Scenario()
    s.irm = IrmConfig(position_step=0.3, yaw_step_deg=90.0, workers=16)
    irm = build_irm(s, progress=False, chunk=10**6)  # one chunk: built in this process
    assert irm.cells_total > 0
    assert "drake-mm: irm.workers 16 capped to 1 (1 work item)" in capsys.readouterr().err


# -- SIGTERM during BP-Net: exit 130 and one line ----------------------------------------------
def _shipped_lower_layers(folder: Path) -> None:
    from rl.policy import DEFAULT_POLICY

    for k in (1, 2):
        (folder / f"layer{k}").mkdir(parents=True)
        for f in ("policy.pt", "policy.json"):
            shutil.copy(DEFAULT_POLICY / f"layer{k}" / f, folder / f"layer{k}")


def test_sigterm_during_bpnet_data_collection_exits_130_with_one_line(tmp_path):
    """Failed before: the process died of the signal (exit 143, no message), the two data
    workers orphaned."""
    out = tmp_path / "run"
    _shipped_lower_layers(out)
    cmd = [sys.executable, "-m", "drake_mm.cli", "train", "--layers", "3", "--out", str(out)]
    cmd += ["--steps-per-layer", "1,1,400", "--bpnet-samples", "100000", "--workers", "2"]
    proc = subprocess.Popen(cmd, cwd=REPO, env=ENV, stderr=subprocess.PIPE, start_new_session=True)
    stderr = _Stderr(proc)
    try:
        # Inside the collection: its bar's line is written when it starts (then once a
        # minute), and its workers exist.
        _wait_until(lambda: "BP-Net data" in stderr.text, "BP-Net's data bar", proc)
        _wait_until(lambda: len(_children(proc.pid)) >= 2, "the data workers", proc)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        err = stderr.all()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("drake-mm train: stopped by SIGTERM in BP-Net's data collection"), err
    assert "continue with --resume" in last and "Traceback" not in err
    assert not (out / "bpnet").exists(), "something of BP-Net was written"
    deadline = time.monotonic() + 10
    while True:  # the workers went with it
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        assert time.monotonic() < deadline, "BP-Net's workers outlived SIGTERM"
        time.sleep(0.05)


FIT_CHILD = """
import sys
from pathlib import Path

from drake_mm.config import Scenario
from rl.learn.config import TrainConfig
from rl.learn.pipeline import train_pipeline
from rl.learn.stop import TrainingInterrupted

cfg = TrainConfig(steps_per_layer=[1, 1, 400], bpnet_samples=60, bpnet_epochs=10_000, workers=1)
try:
    train_pipeline(Path(sys.argv[1]), Scenario(), cfg, layers=(3,))
except TrainingInterrupted as e:
    print(f"drake-mm {e}", file=sys.stderr)
    sys.exit(e.exit_status)
"""


def test_sigterm_during_bpnet_fit_stops_it_with_nothing_written(tmp_path):
    """Failed before: SIGTERM in BP-Net's fit killed the process (exit 143, no message)."""
    out = tmp_path / "run"
    _shipped_lower_layers(out)
    proc = subprocess.Popen(
        [sys.executable, "-c", FIT_CHILD, str(out)], cwd=REPO, env=ENV, stderr=subprocess.PIPE
    )
    stderr = _Stderr(proc)
    try:  # the fit's bar ("BP-Net:") is written when the fit starts
        _wait_until(lambda: "BP-Net:" in stderr.text, "BP-Net's fit bar", proc)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        err = stderr.all()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert (
        err.strip()
        .splitlines()[-1]
        .startswith("drake-mm train: stopped by SIGTERM in BP-Net's fit; nothing of BP-Net written")
    ), err
    assert not (out / "bpnet").exists()


# -- impossible BP-Net sizes, before any training ------------------------------------------------
def test_the_config_minimum_is_what_the_fit_needs():
    from rl.bpnet import MIN_SAMPLES
    from rl.learn.config import BPNET_MIN_SAMPLES

    assert BPNET_MIN_SAMPLES == MIN_SAMPLES


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("bpnet_samples", 0, r"bpnet_samples \(--bpnet-samples\) must be an integer from 10"),
        ("bpnet_samples", 9, r"bpnet_samples \(--bpnet-samples\) must be an integer from 10"),
        ("bpnet_samples", 10**12, r"bpnet_samples .* to 10000000, got 1000000000000"),
        ("bpnet_epochs", 0, r"bpnet_epochs must be an integer from 1 to 10000, got 0"),
        ("bpnet_epochs", 2.5, r"bpnet_epochs must be an integer"),
        ("workers", 0, r"workers \(--workers\) must be an integer from 1"),
        ("gamma", float("nan"), r"gamma must be a number from 0.0 to 1.0"),
        ("steps_per_layer", [1, 0, 1], r"steps_per_layer .* three positive integers"),
    ],
)
def test_impossible_train_config_values_are_rejected_with_field_and_range(field, value, message):
    """Failed before: TrainConfig had no checks (BP-Net's size failed after the layers)."""
    cfg = TrainConfig()
    setattr(cfg, field, value)
    with pytest.raises(ValueError, match=message):
        cfg.validate()
    assert TrainConfig().validate() == TrainConfig()


def test_every_train_config_range_is_checked_by_the_scenario_s_range_loop():
    """TrainConfig and the scenario share one range check (``drake_mm.config.Range`` and
    ``first_out_of_range``): every field's bounds hold and are refused one step outside,
    integer fields refuse fractions and bools and take numpy integers (refused before: the
    old loop only knew Python ints), each message names the field and its flag."""
    import math

    import numpy as np

    from rl.learn.config import RANGES

    for name, (allowed, flag) in RANGES.items():
        integral = TrainConfig.__annotations__[name] is int
        assert allowed.integral == integral, name
        inside = [allowed.low] + ([allowed.high] if math.isfinite(allowed.high) else [])
        outside = [allowed.low - 1, math.inf, True, "1"]
        if math.isfinite(allowed.high):
            outside.append(allowed.high + 1)
        if integral:
            inside.append(np.int64(allowed.low))
            outside.append(allowed.low + 0.5)
        for value in inside:
            assert dc.replace(TrainConfig(), **{name: value}).validate(), (name, value)
        for value in outside:
            field = rf"{name} \({flag}\)" if flag else name
            with pytest.raises(ValueError, match=rf"train: {field} must be an? (integer|number)"):
                dc.replace(TrainConfig(), **{name: value}).validate()


def test_train_bpnet_samples_0_is_refused_before_any_training(tmp_path, capsys):
    """Failed before: ``train --bpnet-samples 0`` trained layers 1-2 (93 s) and then failed."""
    out = tmp_path / "run"
    t0 = time.monotonic()
    rc = main(["train", "--out", str(out), "--bpnet-samples", "0", "--steps-per-layer", "300"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "bpnet_samples (--bpnet-samples) must be an integer from 10" in err
    assert not (out / "layer1").exists() and time.monotonic() - t0 < 60


def test_train_sac_update_flags_reach_the_config_and_are_range_checked(tmp_path, capsys):
    """``--train-freq``, ``--gradient-steps``, ``--batch-size`` set the SAC update schedule of
    every layer (the throughput settings of benchmarks/train_throughput.py); out of range they
    are refused before any training, naming the flag."""
    import argparse

    from rl.cli import add_budget_flags, train_config

    p = argparse.ArgumentParser()
    add_budget_flags(p)
    args = p.parse_args(["--train-freq", "8", "--gradient-steps", "2", "--batch-size", "512"])
    args.seed = 3
    cfg = train_config(args)
    assert (cfg.train_freq, cfg.gradient_steps, cfg.batch_size) == (8, 2, 512)
    kwargs = cfg.sac_kwargs(learning_rate=1e-4, learning_starts=0, seed=3, out=tmp_path)
    assert (kwargs["train_freq"], kwargs["gradient_steps"], kwargs["batch_size"]) == (8, 2, 512)
    out = tmp_path / "run"
    rc = main(["train", "--out", str(out), "--train-freq", "0", "--steps-per-layer", "300"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "train_freq (--train-freq) must be an integer of at least 1" in err, err
    assert not (out / "layer1").exists()


# -- BP-Net metadata errors are CheckpointErrors ---------------------------------------------------
@pytest.fixture(scope="module")
def saved_bpnet(tmp_path_factory):
    from rl.bpnet import BpNet

    folder = tmp_path_factory.mktemp("bpnet")
    BpNet(seed=0).save(folder)
    return folder


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda m: [], "not a JSON object"),
        (lambda m: "text", "not a JSON object"),
        (lambda m: {k: v for k, v in m.items() if k != "x_mean"}, "x_mean is missing"),
        (lambda m: {**m, "x_std": "abc"}, "x_std must be 4 positive finite numbers"),
        (lambda m: {**m, "y_mean": [0, 0, 0]}, "y_mean must be 4 finite numbers"),
        (lambda m: {**m, "y_std": [1, 1, 0, 1]}, "y_std must be 4 positive finite numbers"),
        (lambda m: {**m, "x_mean": [0, None, 0, 0]}, "x_mean must be 4 finite numbers"),
        (lambda m: {k: v for k, v in m.items() if k != "hidden"}, "has layers None"),
    ],
)
def test_damaged_bpnet_metadata_is_a_checkpoint_error_naming_the_file(
    saved_bpnet, tmp_path, edit, message
):
    """Failed before: ``[]`` or a missing ``x_mean`` gave AttributeError / KeyError tracebacks."""
    from rl.bpnet import BpNet

    folder = tmp_path / "bpnet"
    shutil.copytree(saved_bpnet, folder)
    meta = json.loads((folder / "bpnet.json").read_text())
    (folder / "bpnet.json").write_text(json.dumps(edit(meta)))
    with pytest.raises(CheckpointError, match=message) as e:
        BpNet.load(folder)
    assert str(folder / "bpnet.json") in str(e.value)


# -- --lower-from that is no run -----------------------------------------------------------------
def test_lower_from_a_file_or_an_empty_folder_is_no_training_run(tmp_path, capsys):
    """Failed before: "policy checkpoint missing: FILE/layer1/model.zip"."""
    file = tmp_path / "notes.txt"
    file.write_text("x")
    empty = tmp_path / "empty"
    empty.mkdir()
    for src, what in ((file, "is a file, not a training run"), (empty, "is not a training run")):
        out = tmp_path / f"out-{src.name}"
        argv = ["train", "--layers", "3", "--out", str(out), "--lower-from", str(src)]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"--lower-from {src} {what}" in err, err
        assert "policy folder" in err and not out.exists()


def test_lower_from_a_folder_of_sb3_zips_says_how_to_convert_them(tmp_path, capsys):
    """Failed before: the refusal told ``train`` users to pass --trust-pickle, which train
    does not have."""
    src = tmp_path / "other"
    for k in (1, 2):
        (src / f"layer{k}").mkdir(parents=True)
        (src / f"layer{k}" / "model.zip").write_bytes(b"never unpickled")
    argv = ["train", "--layers", "3", "--out", str(tmp_path / "out"), "--lower-from", str(src)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"`drake-mm export-policy {src}`" in err and "pass --trust-pickle" not in err
    assert not (tmp_path / "out" / "layer3").exists()

"""Layered training: BP-Net, a short layer-1 run, frozen layers, resume, checkpoints."""

import dataclasses as dc
import json
import re

import numpy as np
import pytest

from drake_mm.config import Scenario, load_scenario
from rl.bpnet import BpNet, collect_pairs, collect_pairs_parallel
from rl.envs import PreGraspEnv
from rl.errors import CheckpointError
from rl.layers import BaseLayerEnv, frozen
from rl.learn.config import ADDED_FIELDS, TrainConfig
from rl.learn.pipeline import FrozenLayers, train_layer, train_pipeline
from rl.learn.runfiles import check_resume, read_curve
from rl.learn.validation import eval_scenes, evaluate_layer
from rl.policy_io import load_layer, load_layer_policy, params_hash


def _toward_object(obs):
    """A scripted approaching policy (layer-1 observation): turn toward the object, drive."""
    x, y = obs[0], obs[1]
    bearing = np.arctan2(y, x)
    return np.array([1.0 if abs(bearing) < 0.5 else -1.0, np.clip(bearing / 0.375, -1, 1)])


def test_bpnet_beats_a_constant_predictor_on_held_out_data():
    env = PreGraspEnv()

    def grasp_when_reachable(obs):  # a scripted (privileged) grasp decision: |IK| > 0
        return np.array([1.0 if env.ik_count() > 0 else -1.0])

    X, Y, stats = collect_pairs(
        env, _toward_object, grasp_when_reachable, 1500, seed=0, progress=False
    )
    assert X.shape == Y.shape == (1500, 4) and stats["successful"] > 0
    net = BpNet(seed=0)
    hist = net.fit(X, Y, epochs=4, batch=128, progress=False)
    assert hist.val_mse[-1] < 0.5 * hist.constant_val_mse
    # The predicted grasp base pose is a pose near the table for a far start.
    base = net.grasp_base_pose(np.array([2.8, 0.0, np.pi]), X[0])
    assert np.hypot(*base[:2]) < 1.6


def test_bpnet_checkpoint_roundtrip_and_corruption(tmp_path):
    net = BpNet(seed=1)
    net.save(tmp_path)
    again = BpNet.load(tmp_path)
    x = np.array([2.0, 0.1, 1.0, 0.0])
    np.testing.assert_allclose(again.predict(x), net.predict(x))
    (tmp_path / "bpnet.pt").write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="corrupt"):
        BpNet.load(tmp_path)
    with pytest.raises(CheckpointError, match="missing"):
        BpNet.load(tmp_path / "nowhere")


def _small_cfg(**kw):
    """A tiny run, executed as the paper (``--execution none``): the training mechanics; the
    execution rules in training have their own test."""
    base = {
        "execution": "none",
        "steps_per_layer": [3000, 400, 400],
        "eval_every": 1000,
        "eval_episodes": 12,
        "checkpoint_every": 500,
        "learning_starts": 300,
        "bpnet_samples": 400,
        "bpnet_epochs": 1,
    }
    base.update(kw)
    return TrainConfig(**base)


def _shipped_lower_layers(folder):
    """Layers 1-2 of the shipped policy copied into ``folder`` (their policy.pt + .json)."""
    import shutil

    from rl.policy import DEFAULT_POLICY

    for k in (1, 2):
        (folder / f"layer{k}").mkdir()
        for f in ("policy.pt", "policy.json"):
            shutil.copy(DEFAULT_POLICY / f"layer{k}" / f, folder / f"layer{k}")
    return {k: load_layer_policy(folder / f"layer{k}") for k in (1, 2)}


def test_short_layer1_training_improves_the_evaluation_return(tmp_path):
    scenario = Scenario()
    # A larger learning rate than the paper's 1e-4 keeps this run to a few thousand steps.
    cfg = _small_cfg(learning_rate=1e-3, eval_episodes=20)
    scenes = eval_scenes(scenario, cfg.eval_episodes)
    env = BaseLayerEnv(PreGraspEnv(scenario))
    from stable_baselines3 import SAC

    untrained = SAC(
        "MlpPolicy", env, seed=cfg.seed + 1, device="cpu", policy_kwargs={"net_arch": cfg.net_arch}
    )
    before = evaluate_layer(env, frozen(untrained), scenes, 1)
    rec = train_layer(1, tmp_path, scenario, cfg, {}, resume=False, progress=False)
    after = evaluate_layer(env, frozen(load_layer(tmp_path / "layer1" / "model.zip")), scenes, 1)
    assert after["return"] > before["return"]
    assert rec["steps"] == 3000 and (tmp_path / "layer1" / "curve.csv").exists()


def test_frozen_layers_do_not_change_and_resume_continues(tmp_path):
    scenario = Scenario()
    cfg = _small_cfg(steps_per_layer=[600, 600, 400])
    train_pipeline(tmp_path, scenario, cfg, layers=(1,), progress=False)
    l1 = load_layer(tmp_path / "layer1" / "model.zip")
    h1 = params_hash(l1)

    # Interrupt layer 2 after 1 checkpoint (500 steps) by failing in the curve callback.
    import rl.learn.stage as stage_mod

    calls = {"n": 0}
    real = stage_mod.evaluate_layer

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] > 1:  # the first call is the step-0 evaluation
            raise KeyboardInterrupt
        return real(*a, **k)

    cfg2 = _small_cfg(steps_per_layer=[600, 1200, 400], eval_every=600)
    stage_mod.evaluate_layer = flaky
    try:
        with pytest.raises(KeyboardInterrupt):
            train_pipeline(tmp_path, scenario, cfg2, layers=(2,), progress=False)
    finally:
        stage_mod.evaluate_layer = real
    ckpts = sorted((tmp_path / "layer2" / "checkpoints").glob("sac_*_steps.zip"))
    assert ckpts and not (tmp_path / "layer2" / "done.json").exists()

    manifest = train_pipeline(tmp_path, scenario, cfg2, layers=(2,), resume=True, progress=False)
    rec = manifest["results"]["layer2"]
    l2 = load_layer(tmp_path / "layer2" / "final.zip")  # model.zip: the best validated one
    assert l2.num_timesteps == 1200
    # The replay buffer continued from the checkpoint: it holds every step taken.
    buf_path = tmp_path / "layer2" / "checkpoints" / "sac_replay_buffer_1000_steps.pkl"
    from stable_baselines3 import SAC

    m = SAC.load(tmp_path / "layer2" / "final.zip", device="cpu")
    m.load_replay_buffer(buf_path)
    # The 1000-step checkpoint was written after resuming at 500: its buffer holds every
    # transition of both parts.
    assert m.replay_buffer.size() == 1000
    # Layer 1 was frozen throughout.
    assert params_hash(load_layer(tmp_path / "layer1" / "model.zip")) == h1
    assert list(rec["frozen_layer_hashes"].values()) == [h1]
    curve = (tmp_path / "layer2" / "curve.csv").read_text().splitlines()
    steps = [int(line.split(",")[0]) for line in curve[1:]]
    assert steps == sorted(set(steps))  # no duplicated rows after the resume


def test_layer3_trains_with_bpnet_shaping(tmp_path):
    # Layers 1-2 from the shipped policy (its policy.pt + policy.json), then BP-Net and layer 3.
    h = {k: params_hash(p) for k, p in _shipped_lower_layers(tmp_path).items()}
    # Two workers collect BP-Net's data from the layer files.
    cfg = _small_cfg(steps_per_layer=[1, 1, 400], bpnet_samples=300, bpnet_epochs=1, workers=2)
    manifest = train_pipeline(tmp_path, Scenario(), cfg, layers=(3,), progress=False)
    assert (tmp_path / "bpnet" / "bpnet.pt").exists()
    assert (tmp_path / "bpnet" / "bpnet_compact.pt").exists()
    rec = manifest["results"]["layer3"]
    assert {str(k): v for k, v in rec["frozen_layer_hashes"].items()} == {"1": h[1], "2": h[2]}
    saved = json.loads((tmp_path / "train.json").read_text())
    assert set(saved["results"]) >= {"layer3", "bpnet"}
    assert (tmp_path / "curves.png").exists()


def test_bpnet_data_collection_gives_up_with_a_clear_error():
    env = PreGraspEnv()
    with pytest.raises(ValueError, match="pairs after 3 episodes"):
        collect_pairs(
            env,
            lambda o: np.array([-1.0, 0.0]),
            lambda o: np.array([-1.0]),
            50,
            seed=0,
            progress=False,
            max_episodes=3,
        )


def test_bpnet_data_from_worker_processes_is_the_sequential_data(tmp_path):
    lower = _shipped_lower_layers(tmp_path)
    scenario = Scenario()
    env = PreGraspEnv(scenario)
    X1, Y1, stats1 = collect_pairs(
        env, frozen(lower[1]), frozen(lower[2]), 500, seed=7, progress=False
    )
    source = FrozenLayers.of(
        scenario, 1.0, [tmp_path / "layer1", tmp_path / "layer2"], [lower[1], lower[2]]
    )
    assert source.hashes == (params_hash(lower[1]), params_hash(lower[2]))
    # Blocks of 7 episodes: the last pairs come from the middle of a block.
    X2, Y2, stats2 = collect_pairs_parallel(source, 500, 7, workers=2, progress=False, block=7)
    np.testing.assert_array_equal(X1, X2)
    np.testing.assert_array_equal(Y1, Y2)
    assert stats1 == stats2 and stats1["successful"] > 10
    # The episode limit and the workers' own errors reach the caller.
    with pytest.raises(ValueError, match="pairs after 4 episodes"):
        collect_pairs_parallel(source, 10**6, 7, workers=2, progress=False, max_episodes=4)
    wrong = dc.replace(source, hashes=(source.hashes[0], "0" * 64))
    with pytest.raises(CheckpointError, match="layer2 changed"):
        collect_pairs_parallel(wrong, 50, 7, workers=2, progress=False)


def test_keeping_the_policy_in_eval_mode_changes_no_number(tmp_path, monkeypatch):
    import rl.learn.stage as stage_mod

    cfg = _small_cfg(steps_per_layer=[500, 1, 1], eval_every=250, learning_starts=200)
    hashes = []
    for keep in (False, True):
        monkeypatch.setattr(stage_mod, "KEEP_EVAL_MODE", keep)
        out = tmp_path / f"keep{keep}"
        train_pipeline(out, Scenario(), cfg, layers=(1,), progress=False)
        hashes.append(params_hash(load_layer(out / "layer1" / "final.zip")))
        hashes.append((out / "layer1" / "curve.csv").read_text().split("\n")[1:])
    assert hashes[0] == hashes[2]
    assert [r.split(",")[:4] for r in hashes[1]] == [r.split(",")[:4] for r in hashes[3]]


def test_bpnet_fit_estimate_leaves_the_torch_rng_alone():
    import torch

    from rl.bpnet import fit_seconds

    state = torch.get_rng_state()
    one = fit_seconds(20_000, 1)
    assert torch.equal(state, torch.get_rng_state())  # training runs after it are unchanged
    assert one > 0 and fit_seconds(20_000, 3) == pytest.approx(3 * one)


def test_resume_refuses_another_worker_count(tmp_path):

    (tmp_path / "train.json").write_text(json.dumps({"config": dc.asdict(TrainConfig(workers=2))}))
    check_resume(tmp_path, TrainConfig(workers=2), None)  # the run's own count: fine
    with pytest.raises(CheckpointError, match=r"workers = 1 but .* workers = 2"):
        check_resume(tmp_path, TrainConfig(workers=1), None)


def test_missing_policy_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="missing"):
        load_layer(tmp_path / "layer1" / "model.zip")
    (tmp_path / "model.zip").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_layer(tmp_path / "model.zip")


def test_compact_bpnet_predicts_like_the_full_one(tmp_path):
    net = BpNet(seed=2)
    X = np.random.default_rng(0).normal(size=(200, 4))
    net.save(tmp_path / "full")
    net.save_compact(tmp_path / "compact")
    (tmp_path / "compact" / "bpnet.json").write_text((tmp_path / "full" / "bpnet.json").read_text())
    compact = BpNet.load(tmp_path / "compact")
    full = net.predict(X)
    err = np.abs(compact.predict(X) - full).max()
    assert err < 0.02 * max(1.0, np.abs(full).max())
    assert (tmp_path / "compact" / "bpnet_compact.pt").stat().st_size < 6e6


@pytest.mark.parametrize("execution", ["none", "ours"])
def test_selected_model_is_the_best_validated_checkpoint(tmp_path, execution):
    """Training keeps the best validated checkpoint, and validation runs in the training's own
    environment: re-validating under the run's execution rules reproduces the recorded row."""
    from rl.learn.pipeline import make_layer_env
    from rl.learn.validation import selection_key

    steps = 1500 if execution == "none" else 600  # the rules cost IK sets every step
    cfg = _small_cfg(
        steps_per_layer=[steps, 1, 1],
        eval_every=steps // 3,
        learning_rate=1e-3,
        execution=execution,
        **({} if execution == "none" else {"eval_episodes": 6, "learning_starts": 200}),
    )
    rec = train_layer(1, tmp_path, Scenario(), cfg, {}, resume=False, progress=False)
    rows = [r for r in read_curve(tmp_path / "layer1" / "curve.csv")]
    best = max(rows, key=lambda r: selection_key(1, r))  # first of equals, as training keeps
    assert rec["selected_step"] == best["steps"]
    assert rec["selected_success"] == best["success"]
    chosen = load_layer(tmp_path / "layer1" / "model.zip")
    assert params_hash(chosen) == params_hash(load_layer(tmp_path / "layer1" / "best_model.zip"))
    last = load_layer(tmp_path / "layer1" / "final.zip")
    assert last.num_timesteps == steps
    # Re-validating the chosen model reproduces its recorded row (deterministic actions).
    env = make_layer_env(1, Scenario(), cfg, {})
    assert type(env.env).__name__ == ("PreGraspEnv" if execution == "none" else "SupervisedEnv")
    again = evaluate_layer(env, frozen(chosen), eval_scenes(Scenario(), cfg.eval_episodes), 1)
    assert again["success"] == best["success"]
    assert again["return"] == pytest.approx(best["return"])


def test_layer3_without_shaping_on_another_runs_lower_layers(tmp_path):
    import shutil

    from rl.policy import DEFAULT_POLICY, DEFAULT_POLICY_3J, LayeredPolicy

    src = tmp_path / "src"
    for k in (1, 2):
        (src / f"layer{k}").mkdir(parents=True)
        for f in ("policy.pt", "policy.json"):
            shutil.copy(DEFAULT_POLICY_3J / f"layer{k}" / f, src / f"layer{k}")
    cfg = _small_cfg(steps_per_layer=[1, 1, 300], shaping=False, arm_joints=3)
    out = tmp_path / "out"
    manifest = train_pipeline(out, Scenario(), cfg, layers=(3,), progress=False, lower_from=src)
    assert manifest["lower_from"] == str(src) and "bpnet" not in manifest["results"]
    assert not (out / "bpnet").exists()
    policy = LayeredPolicy(out)  # a complete policy folder: the lower layers were copied
    assert policy.arm_joints == 3
    assert params_hash(load_layer_policy(out / "layer1")) == params_hash(
        load_layer_policy(src / "layer1")
    )
    # Another source's layer 2 must not replace the one ``out`` now holds (it would destroy a
    # trained layer): refused before anything is written, the layer as it was.
    other = tmp_path / "other"
    shutil.copytree(src, other)
    for f in ("policy.pt", "policy.json"):  # the six-joint policy's pi_grasp: same spaces
        shutil.copy(DEFAULT_POLICY / "layer2" / f, other / "layer2" / f)
    held = (out / "layer2" / "policy.pt").read_bytes()
    with pytest.raises(ValueError, match=r"layer2 holds a layer 2 of its own"):
        train_pipeline(out, Scenario(), cfg, layers=(3,), progress=False, lower_from=other)
    assert (out / "layer2" / "policy.pt").read_bytes() == held
    # The same source again is no replacement.
    train_pipeline(out, Scenario(), cfg, layers=(3,), progress=False, lower_from=src)
    # Nor is a layer that cannot be read overwritten: it is named, and left as it is.
    (out / "layer2" / "policy.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"layer2 holds a layer 2 that cannot be read"):
        train_pipeline(out, Scenario(), cfg, layers=(3,), progress=False, lower_from=src)
    assert (out / "layer2" / "policy.json").read_text() == "{not json"


def test_a_layer_trained_on_another_runs_lower_layer_equals_the_whole_run(tmp_path):
    """``--layers 2 --lower-from A`` on the layer 1 that ``A`` trained gives the layer 2 that
    one run of layers 1-2 does: every stage is seeded by (seed, layer) alone and the lower
    layer acts the same from its policy.pt as in the run that trained it (how the budget
    study trains a seed's layers 2-3 in another session than its layer 1)."""
    scenario = Scenario()
    cfg = _small_cfg(
        steps_per_layer=[300, 300, 1], eval_every=150, eval_episodes=4, learning_starts=100
    )
    train_pipeline(tmp_path / "whole", scenario, cfg, layers=(1, 2), progress=False)
    train_pipeline(tmp_path / "a", scenario, cfg, layers=(1,), progress=False)
    train_pipeline(
        tmp_path / "b", scenario, cfg, layers=(2,), progress=False, lower_from=tmp_path / "a"
    )
    whole, split = tmp_path / "whole" / "layer2", tmp_path / "b" / "layer2"
    assert params_hash(load_layer_policy(split)) == params_hash(load_layer_policy(whole))

    def curve(folder):  # the validations, without their wall-clock time
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in read_curve(folder)]

    assert curve(split / "curve.csv") == curve(whole / "curve.csv")


def test_sigterm_writes_a_checkpoint_and_resume_finishes(tmp_path, capsys):
    import os
    import signal

    import rl.learn.stage as stage_mod
    from rl.learn.stop import TrainingInterrupted

    scenario = Scenario()
    # No periodic checkpoint before the signal: the stop itself must write one.
    cfg = _small_cfg(steps_per_layer=[900, 400, 400], eval_every=300, checkpoint_every=100_000)
    real = stage_mod.evaluate_layer
    calls = {"n": 0}
    # Whatever this process had before (SIG_DFL, or the handler an earlier ray.init left).
    before = signal.getsignal(signal.SIGTERM)

    def signalling(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:  # the evaluation at step 300, inside model.learn
            os.kill(os.getpid(), signal.SIGTERM)
        return real(*a, **k)

    stage_mod.evaluate_layer = signalling
    try:
        with pytest.raises(TrainingInterrupted, match=r"SIGTERM in ours layer 1 at step 30\d"):
            train_pipeline(tmp_path, scenario, cfg, layers=(1,), progress=False)
    finally:
        stage_mod.evaluate_layer = real
    assert signal.getsignal(signal.SIGTERM) is before  # handlers restored
    ckpts = list((tmp_path / "layer1" / "checkpoints").glob("sac_*_steps.zip"))
    assert len(ckpts) == 1 and not (tmp_path / "layer1" / "done.json").exists()
    # train.json already describes the run that was interrupted.
    assert json.loads((tmp_path / "train.json").read_text())["config"]["steps_per_layer"][0] == 900
    capsys.readouterr()
    train_pipeline(tmp_path, scenario, cfg, layers=(1,), resume=True, progress=False)
    assert re.search(r"resuming from its checkpoint at step 30\d", capsys.readouterr().out)
    assert load_layer(tmp_path / "layer1" / "final.zip").num_timesteps == 900
    # The curve's clock goes on across the resume (wall time of both invocations).
    walls = [r["wall_s"] for r in read_curve(tmp_path / "layer1" / "curve.csv")]
    assert len(walls) >= 4 and walls == sorted(walls) and walls[-1] > walls[1] > 0


def test_resume_refuses_another_configuration_and_skips_a_damaged_checkpoint(tmp_path, capsys):
    scenario = Scenario()
    cfg = _small_cfg(steps_per_layer=[700, 400, 400], checkpoint_every=300, eval_every=700)
    train_pipeline(tmp_path, scenario, cfg, layers=(1,), progress=False)
    other_seed = dc.replace(cfg, seed=5)
    with pytest.raises(CheckpointError, match=r"seed = 5 but .* seed = 0"):
        train_pipeline(tmp_path, scenario, other_seed, layers=(1,), resume=True)
    bigger = dc.replace(cfg, steps_per_layer=[900, 400, 400])
    with pytest.raises(CheckpointError, match=r"steps_per_layer = \[900, 400, 400\] but"):
        train_pipeline(tmp_path, scenario, bigger, layers=(1,), resume=True)

    check_resume(tmp_path, dc.replace(cfg, checkpoint_every=100), None)  # may change on resume
    # An interrupted layer whose newest checkpoint is damaged resumes from the older one.
    d = tmp_path / "layer1"
    (d / "done.json").unlink()
    newest = d / "checkpoints" / "sac_700_steps.zip"  # the layer's last, at its end
    newest.write_bytes(newest.read_bytes()[:1000])  # truncated (an older, non-atomic writer)
    capsys.readouterr()
    train_pipeline(tmp_path, scenario, cfg, layers=(1,), resume=True, progress=False)
    out = capsys.readouterr().out
    assert "sac_700_steps.zip is damaged" in out and "checkpoint at step 600" in out


def test_resume_of_a_run_recorded_before_the_arm_guard_left_training(tmp_path):
    """A run recorded with ``train_without = [final_servo, base_lookahead]`` trained as one
    with the arm guard left out too where the arm stops at once (the guard did nothing to such
    an arm then): it resumes with today's default; with an accelerating arm (where the guard
    acted in that run's training) or any other difference it is refused."""
    cfg = TrainConfig()
    recorded = dc.replace(cfg, train_without=["final_servo", "base_lookahead"])
    (tmp_path / "train.json").write_text(json.dumps({"config": dc.asdict(recorded)}))
    check_resume(tmp_path, cfg, None, scenario=Scenario())
    accel = load_scenario(scenario_text="{control: {arm_dynamics: accel_limited}}")
    with pytest.raises(CheckpointError, match=r"train_without = \['final_servo', 'base_look"):
        check_resume(tmp_path, cfg, None, scenario=accel)
    with pytest.raises(CheckpointError, match="train_without"):
        check_resume(tmp_path, dc.replace(cfg, train_without=["arm_guard"]), None, Scenario())


def test_a_damaged_curve_is_read_without_its_damaged_rows(tmp_path, capsys):
    p = tmp_path / "curve.csv"
    p.write_text("steps,success,return,manip_time,wall_s\n2000,0.5,1.0,,3.0\n4000,0.6,1.")
    assert read_curve(p) == [
        {"steps": 2000, "success": 0.5, "return": 1.0, "manip_time": None, "wall_s": 3.0}
    ]
    assert "dropped 1 damaged row" in capsys.readouterr().out
    p.write_bytes(b"\xff\xfe\x00 not a csv")
    assert read_curve(p) == []
    assert "unreadable" in capsys.readouterr().out


@pytest.mark.slow
def test_sigkill_at_a_random_instant_then_resume_finishes(tmp_path):
    """kill -9 during layer-1 training (no chance to clean up): the newest complete checkpoint
    is picked up and the layer finishes with every step taken."""
    import subprocess
    import sys
    import time

    code = (
        "from pathlib import Path; from drake_mm.config import Scenario; "
        "from rl.learn.config import TrainConfig; from rl.learn.pipeline import train_pipeline; "
        "cfg = TrainConfig(steps_per_layer=[1500, 400, 400], eval_every=1500, eval_episodes=4, "
        "checkpoint_every=200, learning_starts=100); "
        f"train_pipeline(Path({str(tmp_path)!r}), Scenario(), cfg, layers=(1,), progress=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    # Killed the moment the k-th of 7 checkpoints (every 200 of 1500 steps) is complete (its
    # model, written last, is there; only the newest 3 are kept): by construction inside the
    # training, with the next interval under way, on a machine of any speed.
    k = int(np.random.default_rng(7).integers(2, 5))
    ckpts = tmp_path / "layer1" / "checkpoints"
    deadline = time.monotonic() + 600

    def newest() -> int:
        steps = [int(p.stem.split("_")[1]) for p in ckpts.glob("sac_*_steps.zip")]
        return max(steps, default=0)

    while newest() < 200 * k:
        assert proc.poll() is None, "training ended before the checkpoint"
        assert time.monotonic() < deadline, "no checkpoint within 600 s"
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    assert not (tmp_path / "layer1" / "done.json").exists()
    cfg = TrainConfig(  # the same configuration as the killed run (resume checks it)
        steps_per_layer=[1500, 400, 400],
        eval_every=1500,
        eval_episodes=4,
        checkpoint_every=200,
        learning_starts=100,
    )
    train_pipeline(tmp_path, Scenario(), cfg, layers=(1,), resume=True, progress=False)
    assert load_layer(tmp_path / "layer1" / "final.zip").num_timesteps == 1500


def test_extend_continues_a_finished_layer_to_a_larger_budget(tmp_path, capsys):
    scenario = Scenario()
    cfg = _small_cfg(steps_per_layer=[400, 400, 400], checkpoint_every=10_000, eval_every=400)
    train_pipeline(tmp_path, scenario, cfg, layers=(1,), progress=False)
    more = dc.replace(cfg, steps_per_layer=[700, 400, 400])
    with pytest.raises(CheckpointError, match="--extend"):
        train_pipeline(tmp_path, scenario, more, layers=(1,), resume=True, progress=False)
    capsys.readouterr()
    manifest = train_pipeline(tmp_path, scenario, more, layers=(1,), extend=True, progress=False)
    assert "extending from 400 to 700 steps" in capsys.readouterr().out
    assert manifest["results"]["layer1"]["steps"] == 700
    assert manifest["config"]["steps_per_layer"][0] == 700
    assert load_layer(tmp_path / "layer1" / "final.zip").num_timesteps == 700


def test_resume_refuses_a_changed_scenario_naming_the_first_key(tmp_path, capsys):
    """``train.json`` records the scenario (text and SHA-256); ``--resume`` with another world
    is refused before any work, naming the first differing key (it was accepted before)."""
    from drake_mm.config import load_scenario
    from rl.learn.runfiles import scenario_record, write_manifest

    scenario, cfg = Scenario(), TrainConfig(steps_per_layer=[400, 400, 400])
    manifest = write_manifest(tmp_path, "drake-mm train", cfg, tmp_path, {}, scenario)
    assert manifest["scenario"] == scenario_record(scenario)
    assert (
        len(manifest["scenario"]["sha256"]) == 64 and "v_max: 0.1" in manifest["scenario"]["text"]
    )
    changed = load_scenario(
        scenario_text="{noise: {position_per_m: 0, yaw_per_m: 0}, base: {v_max: 0.3}}"
    )
    with pytest.raises(CheckpointError, match=r"scenario base\.v_max = 0\.3 .* base\.v_max = 0\.1"):
        train_pipeline(tmp_path, changed, cfg, layers=(1,), resume=True, progress=False)
    assert not (tmp_path / "layer1").exists()  # refused before any work
    # Where the IRM is cached and how many processes build it change no world: accepted.
    same = load_scenario(scenario_text="{irm: {workers: 1, cache_dir: /tmp/elsewhere}}")
    check_resume(tmp_path, cfg, None, scenario=same)
    # An older run's train.json without a scenario: resumed, with a note that it is unchecked.
    old = json.loads((tmp_path / "train.json").read_text())
    del old["scenario"]
    (tmp_path / "train.json").write_text(json.dumps(old))
    capsys.readouterr()
    check_resume(tmp_path, cfg, None, scenario=changed)
    assert "records no scenario" in capsys.readouterr().out


def test_a_key_added_after_the_record_counts_as_unchanged_at_its_default():
    """A run recorded before drake-mm gained a scenario key resumes while the key keeps its
    default; set to another value, the key is named as the difference."""
    import yaml
    from pydrake.common.yaml import yaml_dump_typed

    from drake_mm.config import load_scenario
    from rl.learn.runfiles import scenario_difference

    recorded = yaml.safe_load(yaml_dump_typed(Scenario()))
    del recorded["base"]["v_max"]  # as if base.v_max had come later
    text = yaml.safe_dump(recorded)
    assert scenario_difference(text, Scenario()) is None
    faster = load_scenario(scenario_text="{base: {v_max: 0.3}}")
    assert scenario_difference(text, faster) == ("base.v_max", "(absent)", 0.3)
    assert scenario_difference(yaml_dump_typed(Scenario()), faster)[0] == "base.v_max"


def test_train_s_default_is_the_lever_set_and_the_paper_s_is_one_flag_each(tmp_path, monkeypatch):
    """``drake-mm train``'s defaults are the levers of results/learning/levers/ (layer 1 ends at
    the first robust pose, layer 2's robust wait penalty and success-paid grasp, layer 3 at 100k
    steps, alpha2 x 3 and neither servo nor lookahead in training, the veto penalty); ``--no-...``,
    ``--alpha2-scale 1`` and ``--train-without none`` give the paper's.
    The layers train in the scaled scenario while train.json records the one given, and a run
    recorded before ``alpha2_scale`` existed resumes only at the scale it trained with (1)."""
    import rl.learn.pipeline as pipeline
    from drake_mm.cli import build_parser
    from rl.cli import train_config

    parser = build_parser()
    cfg = train_config(parser.parse_args(["train", "--out", str(tmp_path)]))
    assert (cfg.layer1_reach, cfg.layer2_wait_robust, cfg.layer2_grasp_success) == (1, 1, 1)
    assert cfg.steps_per_layer == [60_000, 20_000, 100_000] and cfg.alpha2_scale == 3.0
    assert cfg.layer2_veto_penalty and (cfg.layer1_hold, cfg.alpha6_scale) == (3, 3.0)
    assert cfg.layer_env_kwargs(Scenario())["veto_penalty"] == cfg.layer2_veto_scale == 1.0
    scaled = train_config(parser.parse_args(["train", "--layer2-veto-scale", "0.5"]))
    assert scaled.layer_env_kwargs(Scenario())["veto_penalty"] == 0.5
    assert cfg.train_without == ["final_servo", "base_lookahead", "arm_guard"]
    paper_flags = "--no-layer1-reach --no-layer2-wait-robust --no-layer2-grasp-success"
    paper_flags += " --no-layer2-veto-penalty --alpha2-scale 1 --alpha6-scale 1"
    paper_flags += " --train-without none"
    paper = train_config(parser.parse_args(["train", *paper_flags.split()]))
    assert not (paper.layer1_reach or paper.layer2_wait_robust or paper.layer2_grasp_success)
    assert paper.layer1_hold == 0 and paper.alpha6_scale == 1.0  # no reach: no hold past it
    assert not paper.layer2_veto_penalty and paper.train_without == []
    assert paper.layer_env_kwargs(Scenario())["veto_penalty"] == 0.0
    scenario = Scenario()
    assert paper.training_scenario(scenario) is scenario
    # alpha2 is the only reward that changes (alpha6 at 1), by the factor asked for, and the
    # default leaves the servo and the lookahead out of the rules (their settings unchanged).
    world = dc.replace(cfg, alpha2_scale=2.5, alpha6_scale=1.0).training_scenario(scenario)
    assert world.rewards.alpha2 == 2.5 * scenario.rewards.alpha2 < 0
    assert dc.replace(world.rewards, alpha2=scenario.rewards.alpha2) == scenario.rewards
    left_out = ("final_servo", "base_lookahead", "arm_guard")
    assert world.execution.rules == [r for r in scenario.execution.rules if r not in left_out]
    assert dc.replace(world.execution, rules=scenario.execution.rules) == scenario.execution
    assert scenario.rewards.alpha2 == Scenario().rewards.alpha2  # the caller's copy untouched

    seen = []

    def record_layer(layer, out, scenario, *args, **kwargs):
        seen.append(scenario.rewards.alpha2)
        return {}

    monkeypatch.setattr(pipeline, "train_layer", record_layer)
    monkeypatch.setattr(pipeline, "plot_curves", lambda out: None)
    small = _small_cfg(alpha2_scale=3.0)
    train_pipeline(tmp_path, scenario, small, layers=(1,), progress=False)
    assert seen == [3.0 * scenario.rewards.alpha2]
    recorded = json.loads((tmp_path / "train.json").read_text())
    alpha2 = re.search(r"\balpha2: (\S+)", recorded["scenario"]["text"])
    assert alpha2 and float(alpha2.group(1)) == scenario.rewards.alpha2  # as given
    del recorded["config"]["alpha2_scale"]  # a run recorded before the field
    (tmp_path / "train.json").write_text(json.dumps(recorded))
    with pytest.raises(CheckpointError, match=r"alpha2_scale = 3.0 but .* alpha2_scale = 1.0"):
        check_resume(tmp_path, small, None)
    check_resume(tmp_path, dc.replace(small, alpha2_scale=1.0), None)


def _resumes_only_at_the_value_of_before(tmp_path, field: str, value, before) -> None:
    """A run recorded before ``field`` existed (its ``train.json`` lacks it) resumes only at
    ``before``, the value such runs trained with, not at ``value``."""
    small = _small_cfg(**{field: value})
    recorded = {"config": dc.asdict(_small_cfg())}
    del recorded["config"][field]
    (tmp_path / "train.json").write_text(json.dumps(recorded))
    with pytest.raises(CheckpointError, match=rf"{field} = {value!r} but .* {field} = {before!r}"):
        check_resume(tmp_path, small, None)
    check_resume(tmp_path, dc.replace(small, **{field: before}), None)


def test_layer1_shaping_flag_reaches_layer_1_and_a_run_without_it_resumes_only_unshaped(tmp_path):
    """``--layer1-shaping C`` sets the weight layer 1's environment is built with (default 0:
    no ``reach`` term), a bad value names its flag, and a run recorded before the field
    resumes only without shaping."""
    from drake_mm.cli import build_parser
    from rl.cli import train_config

    parser = build_parser()
    cfg = train_config(parser.parse_args(["train", "--layer1-shaping", "1.5"]))
    assert cfg.layer1_shaping == 1.5
    kwargs = cfg.layer_env_kwargs(Scenario())
    assert (kwargs["reach_shaping"], kwargs["gamma"]) == (1.5, cfg.gamma)
    assert train_config(parser.parse_args(["train"])).layer1_shaping == 0.0
    with pytest.raises(ValueError, match=r"layer1_shaping \(--layer1-shaping\)"):
        dc.replace(cfg, layer1_shaping=-1.0).validate()
    _resumes_only_at_the_value_of_before(tmp_path, "layer1_shaping", 1.0, 0.0)


def test_alpha6_scale_scales_only_the_arm_collision_penalty_layer_3_trains_with(tmp_path):
    """``--alpha6-scale S`` trains with eq. (6)'s alpha6 times S (default 3), every other
    reward and the caller's scenario untouched; a bad value names its flag; a run recorded
    before the field resumes only at 1."""
    from drake_mm.cli import build_parser
    from rl.cli import train_config

    parser = build_parser()
    cfg = train_config(parser.parse_args(["train", "--alpha6-scale", "2"]))
    assert cfg.alpha6_scale == 2.0
    assert train_config(parser.parse_args(["train"])).alpha6_scale == 3.0
    scenario = Scenario()
    world = cfg.training_scenario(scenario)
    assert world.rewards.alpha6 == 2.0 * scenario.rewards.alpha6 < 0
    assert world.rewards.alpha2 == cfg.alpha2_scale * scenario.rewards.alpha2
    others = dc.replace(
        world.rewards, alpha2=scenario.rewards.alpha2, alpha6=scenario.rewards.alpha6
    )
    assert others == scenario.rewards
    assert scenario.rewards.alpha6 == Scenario().rewards.alpha6  # the caller's copy untouched
    with pytest.raises(ValueError, match=r"alpha6_scale \(--alpha6-scale\)"):
        dc.replace(cfg, alpha6_scale=-1.0).validate()
    _resumes_only_at_the_value_of_before(tmp_path, "alpha6_scale", 3.0, 1.0)


def test_layer1_hold_flag_reaches_layer_1_and_a_run_without_it_resumes_only_without(tmp_path):
    """``--layer1-hold K`` sets the steps layer 1's environment goes on past the reach (default
    3; none without the reach), a bad value names its flag, a hold asked for without the reach
    is refused, and a run recorded before the field resumes only without a hold."""
    from drake_mm.cli import build_parser
    from rl.cli import train_config
    from rl.layers import BaseLayerEnv
    from rl.registration import make_layer_env

    parser = build_parser()
    cfg = train_config(parser.parse_args(["train", "--layer1-hold", "5"]))
    assert cfg.layer1_hold == 5
    kwargs = cfg.layer_env_kwargs(Scenario())
    assert kwargs["reach_hold"] == 5
    env = make_layer_env(1, **kwargs)
    assert isinstance(env, BaseLayerEnv) and env.hold == 5
    assert env.reach_sigmas == Scenario().execution.sigmas
    assert train_config(parser.parse_args(["train"])).layer1_hold == 3
    with pytest.raises(ValueError, match=r"layer1_hold \(--layer1-hold\)"):
        dc.replace(cfg, layer1_hold=-1).validate()
    with pytest.raises(ValueError, match="needs layer1_reach"):
        dc.replace(cfg, layer1_reach=False).validate()
    # Without the reach the default hold is off; asked for, it is refused.
    no_reach = ["train", "--no-layer1-reach"]
    assert train_config(parser.parse_args(no_reach)).layer1_hold == 0
    with pytest.raises(ValueError, match="needs layer1_reach"):
        train_config(parser.parse_args([*no_reach, "--layer1-hold", "3"])).validate()
    _resumes_only_at_the_value_of_before(tmp_path, "layer1_hold", 2, 0)


def test_ent_coef_init_is_the_starting_value_of_sb3_s_automatic_entropy_coefficient(tmp_path):
    """``--ent-coef-init X`` starts SB3's automatically tuned entropy coefficient at X (default
    1, SB3's own ``"auto"``), and it is still tuned from there; a run recorded before the field
    resumes only at 1."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    from drake_mm.cli import build_parser
    from rl.cli import train_config

    parser = build_parser()
    default = train_config(parser.parse_args(["train", "--out", str(tmp_path)]))
    low = train_config(parser.parse_args(["train", "--ent-coef-init", "0.1"]))
    assert (default.ent_coef_init, low.ent_coef_init) == (1.0, 0.1)
    assert ADDED_FIELDS["ent_coef_init"] == default.ent_coef_init
    with pytest.raises(ValueError, match="ent_coef_init"):
        dc.replace(default, ent_coef_init=0.0).validate()

    def start(cfg) -> SAC:
        kw = cfg.sac_kwargs(learning_rate=1e-4, learning_starts=0, seed=0, out=tmp_path)
        return SAC(env=gym.make("Pendulum-v1"), **kw)

    sb3 = SAC("MlpPolicy", gym.make("Pendulum-v1"), seed=0, device="cpu")  # SB3's "auto"
    for cfg, value in ((default, 1.0), (low, 0.1)):
        model = start(cfg)
        assert model.ent_coef_optimizer is not None  # tuned, not fixed
        # exp(log(x)) in float32: a few ulp of x
        assert float(model.log_ent_coef.detach().exp()) == pytest.approx(value, rel=1e-6)
    assert float(start(default).log_ent_coef.detach()) == float(sb3.log_ent_coef.detach())


def test_layer1_headroom_flag_widens_layer_1_s_action_space_and_its_policy_loads(tmp_path):
    """``--layer1-headroom H`` builds layer 1 with the action space +-(1 + H) (default 0.15; 0: the
    environment's [-1, 1]); a short layer-1 run writes a policy of that space, which the
    composite's loader accepts for layer 1; a bad value names its flag; a run recorded before
    the field resumes only without headroom."""
    from drake_mm.cli import build_parser
    from rl.cli import train_config
    from rl.layers import BaseLayerEnv, check_policy_spaces, policy_headroom
    from rl.registration import make_layer_env

    parser = build_parser()
    cfg = train_config(parser.parse_args(["train", "--layer1-headroom", "0.2"]))
    assert cfg.layer1_headroom == 0.2
    env = make_layer_env(1, **cfg.layer_env_kwargs(Scenario()))
    assert isinstance(env, BaseLayerEnv) and np.all(env.action_space.high == np.float32(1.2))
    assert train_config(parser.parse_args(["train"])).layer1_headroom == 0.15
    with pytest.raises(ValueError, match=r"layer1_headroom \(--layer1-headroom\)"):
        dc.replace(cfg, layer1_headroom=1.5).validate()
    run = tmp_path / "run"
    small = _small_cfg(steps_per_layer=[400, 1, 1], eval_every=400, layer1_headroom=0.2)
    train_pipeline(run, Scenario(), small, layers=(1,), progress=False)
    policy = load_layer_policy(run / "layer1")
    assert np.all(policy.action_space.high == np.float32(1.2))
    assert policy_headroom(policy) == pytest.approx(0.2, abs=1e-6)
    check_policy_spaces(policy, "layer1", 6, run / "layer1")  # fits its layer
    with pytest.raises(CheckpointError, match="does not fit the layer2 environment"):
        check_policy_spaces(policy, "layer2", 6, run / "layer1")
    _resumes_only_at_the_value_of_before(tmp_path, "layer1_headroom", 0.2, 0.0)

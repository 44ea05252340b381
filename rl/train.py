"""Layered training: L1 SAC pi_base -> L2 pi_grasp (SAC hybrid head) -> BP-Net -> L3 SAC pi_arm.

Output folder layout (``--out DIR``)::

    DIR/train.json                 command, configuration, per-layer results (written last)
    DIR/layer{1,2,3}/model.zip     the selected layer policy (SB3 SAC): the checkpoint with the
                                   best validation result (``select_best``), else the last
    DIR/layer{k}/policy.{pt,json}  its policy alone, tensors + spec (the files that ship; loading
                                   them runs no code, see rl/policy_io.py)
    DIR/layer{k}/final.zip         the last model of the run (resumable)
    DIR/layer{k}/curve.csv         validation success, return, grasp time vs environment steps
    DIR/layer{k}/checkpoints/      model + replay buffer every ``checkpoint_every`` steps (3 kept)
    DIR/layer{k}/done.json         written when the layer finished (resume skips it)
    DIR/bpnet/                     BP-Net weights, standardisation and training history
    DIR/tb/                        TensorBoard logs

Layer 2 uses a *hybrid head*: SAC outputs a grasp score a in [-1, 1] and the robot grasps when
(a + 1) / 2 > tau_grasp (0.8). This is the paper's HyRL treatment of the binary action with its
tau_grasp threshold, keeps the off-policy sample efficiency of SAC and the same machinery as the
other layers; a DQN head would ignore tau_grasp and explore the episode-ending action with
epsilon-greedy coin flips.

Beyond the paper (the shipped six-joint ``ours``; each a ``TrainConfig`` field):

* ``arm_joints = 6``: pi_arm commands and observes all six joints (3: the paper's ``ours-3j``).
* ``layer2_wait_penalty``: layer 2 also pays eq. (2)'s time penalty tau_time for every step it
  drives on from a base pose where the IK set was robustly non-empty — non-empty there and one
  step before (the env's ``wait`` term). Without it (the landed behaviour) pi_grasp waited
  ~2.4 control steps after the IK set became non-empty, since |IK| stays constant there and
  only the discount made waiting costly. Two variants failed in trial runs (seed 0, same
  layer 1): the plain time penalty on every step (with gamma = 0.95 the discounted penalty of
  the ~11-step approach nearly cancels the discounted grasp reward, so grasping at once and
  failing looks almost as good: layer 2 stayed below 30 % success), and the penalty from the
  first valid pose on (it grasped 0.8 steps after entering the IK region but one step too
  early in 8 % of the episodes, IK set still empty, with or without noise).
* ``select_best``: each layer keeps the checkpoint with the best validation result (success,
  then return; for layer 3 success, then the grasp time) on the fixed validation scenes
  (seed ``EVAL_SEED``, never an evaluation seed) instead of the last one: layer 2's success
  swings late in its budget.
* ``arm_learning_rate = 3e-4`` for layer 3 (layers 1-2 keep the paper's 1e-4): with six
  action dimensions and the infinity-norm gap of eqs. (6)/(7) (only the worst joint counts),
  the paper's rate lowered the validation grasp time only from 7.4 s to 4.4 s in 25k steps
  (seed 0); 3e-4 got there in 12k steps.
* ``shaping = False`` trains pi_arm without the BP-Net reward (Fig. 6 of the paper).
"""

import csv
import dataclasses as dc
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from drake_mm.config import Scenario
from drake_mm.scenes import Scene, sample_scenes
from rl.bpnet import BpNet, collect_pairs, collect_pairs_parallel
from rl.envs import PreGraspEnv
from rl.errors import CheckpointError
from rl.layers import ArmLayerEnv, BaseLayerEnv, GraspLayerEnv, frozen
from rl.policy_io import save_policy

EVAL_SEED = 12345


@dc.dataclass
class TrainConfig:
    """Budget and hyper-parameters of the layered training (see the module docstring)."""

    steps_per_layer: list[int] = dc.field(default_factory=lambda: [20_000, 20_000, 25_000])
    seed: int = 0
    method: str = "ours"
    arm_joints: int = 6
    shaping: bool = True
    layer2_wait_penalty: bool = True
    select_best: bool = True
    learning_rate: float = 1e-4
    arm_learning_rate: float = 3e-4
    gamma: float = 0.95
    net_arch: list[int] = dc.field(default_factory=lambda: [128, 128, 128])
    batch_size: int = 256
    learning_starts: int = 1000
    train_freq: int = 1
    gradient_steps: int = 1
    buffer_size: int = 200_000
    eval_every: int = 2000
    eval_episodes: int = 50
    checkpoint_every: int = 5000
    bpnet_samples: int = 200_000
    bpnet_epochs: int = 3
    noise_scale: float = 1.0
    grasp_bias: float = -1.5
    layer2_learning_starts: int = 0
    # Torch threads and BP-Net's data processes (``train --workers``). The data are the same
    # for any count; the networks are reproducible for a fixed count only (torch's CPU kernels
    # may round differently on other thread counts: layer 3's SAC updates do).
    workers: int = 1


def _grasp_averse(model, bias: float) -> None:
    """Starts the layer-2 actor with its grasp score's mean at tanh(bias) (about -0.9): the
    grasp ends the episode, and an unbiased initial policy (P(grasp) ~ 24 % per step under
    tau_grasp = 0.8) would almost never let the frozen pi_base reach the IK region during
    exploration. The standard deviation is unchanged, so grasps are still explored."""
    import torch

    with torch.no_grad():
        model.actor.mu.bias.fill_(bias)


def params_hash(model) -> str:
    """SHA-256 of a model's (or a bare policy's) parameters, to verify frozen layers do not
    change."""
    policy = model.policy if hasattr(model, "policy") else model
    h = hashlib.sha256()
    for name, t in sorted(policy.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().numpy().tobytes())
    return h.hexdigest()


def eval_scenes(scenario: Scenario, n: int) -> list[Scene]:
    """The fixed evaluation scenes of the learning curves."""
    return sample_scenes(scenario.sampler, n, EVAL_SEED)


def evaluate_layer(layer_env, policy, scenes: list[Scene], layer: int) -> dict:
    """Success rate, mean return and mean grasp time of ``policy`` on fixed scenes
    (deterministic actions).

    Success: layer 1 reaches a base pose with |IK| > 0 without collision; layers 2 and 3 grasp
    with |IK| > 0 for the true object pose.
    """
    returns, successes, manip, total = [], [], [], []
    steps = 0
    for scene in scenes:
        obs, _ = layer_env.reset(options={"scene": scene})
        ret, reached = 0.0, False
        while True:
            obs, r, term, trunc, info = layer_env.step(policy(obs))
            steps += 1
            ret += r
            reached |= info["ik_count"] > 0 and not info["collided"]
            if term or trunc:
                break
        ok = reached if layer == 1 else bool(info["success"])
        successes.append(ok)
        returns.append(ret)
        if info["success"] and info["manip_time"] is not None:
            manip.append(info["manip_time"])
            total.append(info["manip_time"] + info["nav_time"])
    return {
        "success": float(np.mean(successes)),
        "return": float(np.mean(returns)),
        "manip_time": float(np.mean(manip)) if manip else None,
        "total_time": float(np.mean(total)) if total else None,
        "steps": steps,
    }


def selection_key(layer: int, row: dict) -> tuple[float, ...]:
    """Validation ranking of a checkpoint (larger is better): success first, then the return
    (layers 1, 2) or the negated mean grasp time (layer 3)."""
    if layer == 3:  # ties (e.g. no success at all) go to the larger return
        manip = row.get("manip_time")
        return (row["success"], -manip if manip is not None else -np.inf, row["return"])
    return (row["success"], row["return"])


def _make_layer_env(layer: int, scenario: Scenario, cfg: TrainConfig, lower: dict):
    env = PreGraspEnv(scenario, noise_scale=cfg.noise_scale, arm_joints=cfg.arm_joints)
    if layer == 1:
        return BaseLayerEnv(env)
    if layer == 2:
        return GraspLayerEnv(env, frozen(lower[1]), wait_penalty=cfg.layer2_wait_penalty)
    bpnet = lower.get("bpnet") if cfg.shaping else None
    return ArmLayerEnv(env, frozen(lower[1]), frozen(lower[2]), bpnet)


def _checkpoints(folder: Path) -> list[tuple[Path, Path, int]]:
    """Complete (model, replay buffer, steps) pairs in a checkpoint folder, newest first."""
    found = []
    for zip_path in folder.glob("sac_*_steps.zip"):
        try:
            steps = int(zip_path.stem.split("_")[-2])
        except ValueError:
            continue
        buf = folder / f"sac_replay_buffer_{steps}_steps.pkl"
        if buf.exists():
            found.append((zip_path, buf, steps))
    return sorted(found, key=lambda c: -c[2])


def _latest_checkpoint(folder: Path) -> tuple[Path, Path, int] | None:
    found = _checkpoints(folder)
    return found[0] if found else None


def _load_checkpoint(folder: Path, env, label: str, algo=None, attach=None):
    """The newest checkpoint of a stage that loads (model and replay buffer), saying which; a
    damaged one is reported and skipped. None when there is none.

    Args:
        algo: The SB3 algorithm class (default SAC).
        attach: Called with the loaded model before use (e.g. to re-attach a frozen prior).
    """
    from stable_baselines3 import SAC

    algo = algo or SAC
    for zip_path, buf, steps in _checkpoints(folder):
        try:
            model = algo.load(zip_path, env=env, device="cpu")
            model.load_replay_buffer(buf)
        except Exception as e:  # truncated or damaged files of an older, non-atomic writer
            msg = " ".join(str(e).split())[:120] or type(e).__name__
            print(f"{label}: checkpoint {zip_path.name} is damaged ({msg}); trying older")
            continue
        if attach is not None:
            attach(model)
        print(f"{label}: resuming from its checkpoint at step {steps} ({zip_path})")
        return model, steps
    return None


def load_layer_policy(folder: Path, trust_pickle: bool = False):
    """A layer folder's policy for acting: ``policy.json`` + ``policy.pt`` (no code runs on
    load; see :mod:`rl.policy_io`). SB3's ``model.zip`` / ``policy.zip`` load through pickle
    and are only read with ``trust_pickle`` (the training run's own files).

    Raises:
        CheckpointError: missing or damaged files, or only pickle files without trust.
    """
    from rl.policy_io import load_policy

    folder = Path(folder)
    if (folder / "policy.json").exists():
        return load_policy(folder / "policy.json")
    zips = [z for z in ("model.zip", "policy.zip") if (folder / z).exists()]
    if zips and not trust_pickle:
        raise CheckpointError(
            f"{folder} has only SB3 {zips[0]} (pickle, which can run code when loaded); if you "
            f"trust it, pass --trust-pickle or convert it with "
            f"`drake-mm export-policy {folder.parent}`"
        )
    return load_layer(folder / "model.zip")


def load_layer(path: Path):
    """A trained layer (SB3 SAC model, or its bare policy), with a clear error when missing or
    corrupt. ``layerK/model.zip`` is the full model (resumable); when only the small
    ``layerK/policy.zip`` is present (the shipped files), the policy is loaded instead."""
    from stable_baselines3 import SAC
    from stable_baselines3.sac.policies import SACPolicy

    path = Path(path)
    policy_path = path.with_name("policy.zip")
    if not path.exists() and policy_path.exists():
        try:
            return SACPolicy.load(str(policy_path), device="cpu")
        except Exception as e:
            raise CheckpointError(f"corrupt policy checkpoint {policy_path}: {e}") from None
    if not path.exists():
        raise CheckpointError(f"policy checkpoint missing: {path}")
    try:
        return SAC.load(path, device="cpu")
    except Exception as e:
        raise CheckpointError(f"corrupt policy checkpoint {path}: {e}") from None


@dc.dataclass
class StageSpec:
    """One trained policy of a pipeline (a layer of ``ours``, a stage of CL, or HRL).

    Attributes:
        name: Its folder below the run folder (``layer1``, ``stage2``, ``hrl``).
        index: Validation semantics (:func:`evaluate_layer`, :func:`selection_key`): 1 counts
            reaching the IK region, 2 a grasp, 3 a grasp ranked by its grasp time.
        budget: Environment steps.
        make_env: A new training (or validation) environment.
        algo: The SB3 algorithm class (SAC, :class:`rl.hybrid.HybridSAC`).
        model_kwargs: Keyword arguments of ``algo`` besides the environment.
        label: Shown on the progress bar and log lines (``ours layer 1``).
        frozen: Models (by name: the layer or stage) whose parameters must not change while
            this one trains.
        init: Called with a new model (e.g. the grasp-averse start of layer 2).
        attach: Called with every loaded model of this stage (e.g. its frozen prior).
        pipeline: (environment steps of the pipeline before this stage, in all), for the
            pipeline's ETA.
        after: Seconds of the pipeline's work besides its stages still ahead (BP-Net), given
            the seconds of one validation environment step; for the pipeline's ETA.
    """

    name: str
    index: int
    budget: int
    make_env: Callable[[], Any]
    algo: Any
    model_kwargs: dict
    label: str
    frozen: dict = dc.field(default_factory=dict)
    init: Callable[[Any], None] | None = None
    attach: Callable[[Any], None] | None = None
    pipeline: tuple[int, int] = (0, 0)
    after: Callable[[float], float] | None = None


def bpnet_seconds(cfg: TrainConfig, step_seconds: float) -> float:
    """About how long BP-Net's stage takes: its episodes at ``step_seconds`` per environment
    step (the validation's rate) on ``cfg.workers`` processes, and the fit (timed batches)."""
    from rl.bpnet import fit_seconds

    collect = cfg.bpnet_samples * step_seconds / max(1, cfg.workers)
    return collect + fit_seconds(cfg.bpnet_samples, cfg.bpnet_epochs)


def _layer_spec(layer: int, out: Path, scenario: Scenario, cfg: TrainConfig, lower: dict):
    from stable_baselines3 import SAC

    kwargs = {
        "policy": "MlpPolicy",
        "learning_rate": cfg.arm_learning_rate if layer == 3 else cfg.learning_rate,
        "gamma": cfg.gamma,
        "batch_size": cfg.batch_size,
        "learning_starts": cfg.layer2_learning_starts if layer == 2 else cfg.learning_starts,
        "train_freq": cfg.train_freq,
        "gradient_steps": cfg.gradient_steps,
        "buffer_size": cfg.buffer_size,
        "policy_kwargs": {"net_arch": list(cfg.net_arch)},
        "tensorboard_log": str(out / "tb"),
        "seed": cfg.seed + layer,
        "device": "cpu",
        "verbose": 0,
    }
    total = sum(cfg.steps_per_layer)
    return StageSpec(
        name=f"layer{layer}",
        index=layer,
        budget=cfg.steps_per_layer[layer - 1],
        make_env=lambda: _make_layer_env(layer, scenario, cfg, lower),
        algo=SAC,
        model_kwargs=kwargs,
        label=f"{'ours-3j' if cfg.arm_joints == 3 else 'ours'} layer {layer}",
        frozen={str(k): m for k, m in lower.items() if k in (1, 2)},
        init=(lambda m: _grasp_averse(m, cfg.grasp_bias)) if layer == 2 else None,
        pipeline=(sum(cfg.steps_per_layer[: layer - 1]), total),
        after=(lambda s: bpnet_seconds(cfg, s)) if layer < 3 and cfg.shaping else None,
    )


def train_layer(
    layer: int,
    out: Path,
    scenario: Scenario,
    cfg: TrainConfig,
    lower: dict,
    resume: bool,
    progress: bool = True,
    extend: bool = False,
) -> dict:
    """Trains (or resumes, or skips when done) one layer of ``ours``; returns its record."""
    spec = _layer_spec(layer, out, scenario, cfg, lower)
    record = train_stage(spec, out, scenario, cfg, resume, progress, extend)
    record["layer"] = layer
    return record


KEEP_EVAL_MODE = True  # False: SB3's own mode switches (tests compare the two)


def keep_eval_mode(model) -> None:
    """Stops SB3's two mode switches per environment step (``predict`` puts every submodule
    of the policy in evaluation mode, ``train`` back in training mode; ~3 % of a layer's
    time). The mode only changes what dropout and batch-norm modules compute; a policy with
    neither is left in evaluation mode for good (the same numbers), others are not touched."""
    from torch import nn

    policy = model.policy
    mode_dependent = (nn.modules.dropout._DropoutNd, nn.modules.batchnorm._NormBase)
    if not KEEP_EVAL_MODE or any(isinstance(m, mode_dependent) for m in policy.modules()):
        return
    policy.set_training_mode(False)
    policy.set_training_mode = lambda mode: None


def _duration(seconds: float) -> str:
    seconds = max(0.0, float(seconds))
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def train_stage(
    spec: StageSpec,
    out: Path,
    scenario: Scenario,
    cfg: TrainConfig,
    resume: bool,
    progress: bool = True,
    extend: bool = False,
) -> dict:
    """Trains (or resumes, or skips when done) one stage; returns its result record. With
    ``extend``, a finished stage with fewer steps than the budget continues from its last
    checkpoint to the new budget.

    Shows a labelled progress bar with the stage's ETA (on a terminal) and prints one plain
    line per validation (step, success, return, rate, stage and pipeline ETA) that also lands
    in log files; every validation, the last included, is written to TensorBoard.
    """
    import sys

    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from tqdm import tqdm

    folder = out / spec.name
    done = folder / "done.json"
    total = spec.budget
    if resume and done.exists():
        record = json.loads(done.read_text())
        if not (extend and record["steps"] < total):
            return record
        print(f"{spec.label}: extending from {record['steps']} to {total} steps")
    folder.mkdir(parents=True, exist_ok=True)
    env = spec.make_env()
    eval_env = spec.make_env()
    scenes = eval_scenes(scenario, cfg.eval_episodes)
    ckpt = (
        _load_checkpoint(folder / "checkpoints", env, spec.label, spec.algo, spec.attach)
        if resume
        else None
    )
    if resume and ckpt is None:
        print(f"{spec.label}: no checkpoint to resume from; training it from step 0")
    curve_path = folder / "curve.csv"
    wall_before = 0.0  # wall time of the earlier invocations (a resume continues the clock)
    if ckpt is not None:
        model, start_steps = ckpt
        rows = [r for r in _read_curve(curve_path) if r["steps"] <= start_steps]
        wall_before = float(rows[-1]["wall_s"]) if rows else 0.0
    else:
        model = spec.algo(env=env, **spec.model_kwargs)
        if spec.attach is not None:
            spec.attach(model)
        start_steps = 0
        rows = []
        if spec.init is not None:
            spec.init(model)
    keep_eval_mode(model)
    frozen_hashes = {k: params_hash(m) for k, m in spec.frozen.items()}
    best = _Best(folder, spec.index, start_steps if ckpt is not None else None)
    before, pipeline_total = spec.pipeline
    t0 = time.perf_counter()

    def validate(m, steps: int, wall_s: float) -> dict:
        t_val = time.perf_counter()
        res = evaluate_layer(eval_env, frozen(m), scenes, spec.index)
        step_s = (time.perf_counter() - t_val) / max(1, res["steps"])
        row = {
            "steps": steps,
            "success": res["success"],
            "return": res["return"],
            "manip_time": res["manip_time"],
            "wall_s": wall_before + wall_s,
        }
        rows.append(row)
        _write_curve(curve_path, rows)
        best.offer(m, row)
        trained = steps - start_steps
        line = (
            f"{spec.label}: step {steps}/{total}, validation success {row['success']:.2f}, "
            f"return {row['return']:.3g}"
        )
        if trained > 0 and wall_s > 0:
            rate = trained / wall_s
            ahead = (pipeline_total - before - steps) / rate
            ahead += spec.after(step_s) if spec.after is not None else 0.0
            line += (
                f", {rate:.0f} steps/s, ETA {_duration((total - steps) / rate)}"
                f" (pipeline {_duration(ahead)})"
            )
        (tqdm.write if bar is not None else print)(line)
        sys.stdout.flush()
        return row

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            if bar is not None:
                bar.update(1)
            if self.num_timesteps % cfg.eval_every == 0:
                row = validate(self.model, self.num_timesteps, time.perf_counter() - t0)
                self.logger.record("eval/success", row["success"])
                self.logger.record("eval/return", row["return"])
            return True

    bar = None
    if not rows:
        validate(model, 0, 0.0)

    class Checkpoint(BaseCallback):
        """Model + replay buffer every ``checkpoint_every`` steps, taken at the end of the
        rollout, i.e. after that step's transition is in the buffer (SB3's CheckpointCallback
        saves one transition short), so a resumed run has every transition taken."""

        def __init__(self):
            super().__init__()
            self.next = (start_steps // cfg.checkpoint_every + 1) * cfg.checkpoint_every

        def _on_step(self) -> bool:
            return not STOP.requested

        def _on_rollout_end(self) -> None:
            if self.num_timesteps >= self.next:
                _save_checkpoint(self.model, folder / "checkpoints")
                self.next += cfg.checkpoint_every

    callbacks = CallbackList([Checkpoint(), Curve()])
    remaining = total - start_steps
    if remaining > 0:
        if progress and sys.stderr.isatty():
            bar = tqdm(
                total=total, initial=start_steps, desc=spec.label, unit="step", smoothing=0.05
            )
        try:
            with STOP.armed():
                model.learn(
                    remaining,
                    callback=callbacks,
                    reset_num_timesteps=ckpt is None,
                    tb_log_name=spec.name,
                )
        finally:
            if bar is not None:
                bar.close()
                bar = None
        if STOP.requested:
            path = _save_checkpoint(model, folder / "checkpoints")
            raise TrainingInterrupted(
                f"train: stopped by {STOP.signal_name} in {spec.label} at step "
                f"{model.num_timesteps}; checkpoint {path.name} written, continue with --resume"
            )
    train_s = time.perf_counter() - t0
    if rows[-1]["steps"] != model.num_timesteps:  # the last model is always a candidate
        validate(model, model.num_timesteps, train_s)
    if remaining > 0:  # the last validation reaches TensorBoard too (SB3 dumps per episode)
        model.logger.record("eval/success", rows[-1]["success"])
        model.logger.record("eval/return", rows[-1]["return"])
        model.logger.dump(model.num_timesteps)
    _save_atomic(model, folder / "final.zip")
    _save_checkpoint(model, folder / "checkpoints")  # where --extend continues from
    for k, h in frozen_hashes.items():
        if params_hash(spec.frozen[k]) != h:
            raise RuntimeError(f"frozen model {k} changed while training {spec.label}")
    selected = rows[-1]
    if cfg.select_best and best.row is not None:
        selected = best.row
        model = spec.algo.load(best.path, device="cpu")
        if spec.attach is not None:
            spec.attach(model)
    _save_atomic(model, folder / "model.zip")
    save_policy(model.policy, folder / "policy")  # policy.pt + policy.json: the files that ship
    final = rows[-1]["success"]
    reach = next((int(r["steps"]) for r in rows if r["success"] >= 0.9 * final), None)
    record = {
        "stage": spec.name,
        "steps": total,
        "final_success": final,
        "final_return": rows[-1]["return"],
        "selected_step": int(selected["steps"]),
        "selected_success": selected["success"],
        "selected_return": selected["return"],
        "selected_manip_time": selected["manip_time"],
        "steps_to_90pct_of_final": reach,
        "train_seconds": train_s,
        "env_steps_per_s": remaining / train_s if remaining > 0 and train_s > 0 else None,
        "frozen_layer_hashes": frozen_hashes,
        "params_hash": params_hash(model),
    }
    tmp = done.with_name(done.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=2))
    tmp.replace(done)
    return record


def _save_checkpoint(model, d: Path) -> Path:
    """Model + replay buffer at the model's step count, each through a temporary file; the
    model is written last, so its presence marks a complete pair."""
    d.mkdir(parents=True, exist_ok=True)
    n = model.num_timesteps
    buf = d / f"sac_replay_buffer_{n}_steps.pkl"
    tmp = d / f".sac_replay_buffer_{n}_steps.tmp.pkl"
    model.save_replay_buffer(tmp)
    tmp.replace(buf)
    path = d / f"sac_{n}_steps.zip"
    _save_atomic(model, path)
    _prune_checkpoints(d)
    return path


KEEP_CHECKPOINTS = 3  # the newest complete pairs kept (a damaged newest falls back to older)


def _prune_checkpoints(d: Path, keep: int = KEEP_CHECKPOINTS) -> None:
    """Deletes all but the newest ``keep`` complete checkpoints (each replay buffer is ~25 MB
    at the default budget)."""
    for zip_path, buf, _ in _checkpoints(d)[keep:]:
        zip_path.unlink(missing_ok=True)
        buf.unlink(missing_ok=True)


class TrainingInterrupted(Exception):  # noqa: N818 (a stop, not an error)
    """Training stopped by SIGINT/SIGTERM after writing a checkpoint (message says which);
    the CLI exits with status 130 as for Ctrl-C."""

    exit_status = 130


class _Stop:
    """SIGINT / SIGTERM while a layer trains: finish the current step, write a checkpoint,
    stop cleanly. Outside that phase the signals act as usual (Ctrl-C interrupts at once)."""

    def __init__(self):
        self.requested = False
        self.signal_name = ""

    def _handler(self, signum, frame):
        import signal

        self.requested = True
        self.signal_name = signal.Signals(signum).name

    def armed(self):
        import contextlib
        import signal
        import threading

        @contextlib.contextmanager
        def ctx():
            self.requested, self.signal_name = False, ""
            if threading.current_thread() is not threading.main_thread():
                yield
                return
            old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
            try:
                yield
            finally:
                for s, h in old.items():
                    signal.signal(s, h)

        return ctx()


STOP = _Stop()


def _save_atomic(obj, path: Path) -> None:
    """``obj.save`` (an SB3 model or policy) to a temporary file, then renamed onto ``path``."""
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    obj.save(str(tmp))
    tmp.replace(path)


class _Best:
    """The best validated model of a layer so far (``best_model.zip`` + ``best.json``).

    Args:
        folder: The layer's folder.
        layer: Layer number (selects the ranking, :func:`selection_key`).
        resume_step: When resuming from a checkpoint at this step, a best model recorded
            after it is discarded (its run was lost); None starts afresh.
    """

    def __init__(self, folder: Path, layer: int, resume_step: int | None):
        self.path = folder / "best_model.zip"
        self.meta = folder / "best.json"
        self.layer = layer
        self.row: dict | None = None
        if resume_step is not None and self.meta.exists() and self.path.exists():
            try:
                row = json.loads(self.meta.read_text())
            except (OSError, ValueError):
                row = None
            if row is not None and row.get("steps", resume_step + 1) <= resume_step:
                self.row = row
        if self.row is None:
            self.meta.unlink(missing_ok=True)

    def offer(self, model, row: dict) -> None:
        if self.row is not None and selection_key(self.layer, row) <= selection_key(
            self.layer, self.row
        ):
            return
        _save_atomic(model, self.path)
        tmp = self.meta.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(row, indent=2))
        tmp.replace(self.meta)
        self.row = dict(row)


def _read_curve(path: Path) -> list[dict]:
    """Rows of a learning-curve CSV, with their numeric types restored."""
    if not path.exists():
        return []
    try:
        with open(path) as f:
            raw = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        print(f"{path}: unreadable ({e}); the curve restarts from the checkpoint")
        return []
    rows, damaged = [], 0
    for r in raw:
        try:
            rows.append(
                {
                    "steps": int(r["steps"]),
                    "success": float(r["success"]),
                    "return": float(r["return"]),
                    "manip_time": float(r["manip_time"]) if r["manip_time"] else None,
                    "wall_s": float(r["wall_s"]),
                }
            )
        except (KeyError, TypeError, ValueError):
            damaged += 1
    if damaged:
        print(f"{path}: dropped {damaged} damaged row(s)")
    return rows


def _write_curve(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["steps", "success", "return", "manip_time", "wall_s"])
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


@dc.dataclass(frozen=True)
class FrozenLayers:
    """The BP-Net data workers' recipe (picklable): the environment, and layers 1-2 loaded
    from their policy files, checked against the parameters the pipeline holds."""

    scenario: Scenario
    noise_scale: float
    folders: tuple[str, str]
    hashes: tuple[str, str]

    @classmethod
    def of(cls, scenario: Scenario, noise_scale: float, folders, policies) -> "FrozenLayers":
        """The recipe for layers 1-2 in ``folders``, as the caller holds them (``policies``)."""
        (f1, f2), (p1, p2) = folders, policies
        return cls(scenario, noise_scale, (str(f1), str(f2)), (params_hash(p1), params_hash(p2)))

    def build(self) -> tuple:
        policies = []
        for folder, expected in zip(self.folders, self.hashes, strict=True):
            policy = load_layer_policy(Path(folder))
            if params_hash(policy) != expected:
                raise CheckpointError(
                    f"{folder} changed while BP-Net's data was collected (parameter hash "
                    f"{params_hash(policy)[:12]}, expected {expected[:12]})"
                )
            policies.append(frozen(policy))
        return PreGraspEnv(self.scenario, noise_scale=self.noise_scale), *policies


def train_bpnet(
    out: Path,
    scenario: Scenario,
    cfg: TrainConfig,
    lower: dict,
    resume: bool,
    progress: bool = True,
) -> tuple[BpNet, dict]:
    """Collects BP-Net's pairs with the frozen layers 1-2 and fits it (``out/bpnet``).

    With ``cfg.workers`` > 1 the episodes run in that many processes (the same pairs: see
    :func:`rl.bpnet.collect_pairs_parallel`), which load layers 1-2 from ``out/layer{1,2}``."""
    folder = out / "bpnet"
    if resume and (folder / "history.json").exists():
        return BpNet.load(folder), json.loads((folder / "history.json").read_text())
    t0 = time.perf_counter()
    files = [out / f"layer{k}" / "policy.json" for k in (1, 2)]
    if cfg.workers > 1 and all(f.exists() for f in files):
        source = FrozenLayers.of(
            scenario, cfg.noise_scale, [out / "layer1", out / "layer2"], [lower[1], lower[2]]
        )
        X, Y, stats = collect_pairs_parallel(
            source, cfg.bpnet_samples, cfg.seed + 1000, cfg.workers, progress
        )
    else:
        env = PreGraspEnv(scenario, noise_scale=cfg.noise_scale)
        pi_base, pi_grasp = frozen(lower[1]), frozen(lower[2])
        X, Y, stats = collect_pairs(
            env, pi_base, pi_grasp, cfg.bpnet_samples, cfg.seed + 1000, progress
        )
    collect_s = time.perf_counter() - t0
    net = BpNet(seed=cfg.seed)
    t0 = time.perf_counter()
    hist = net.fit(X, Y, epochs=cfg.bpnet_epochs, seed=cfg.seed, progress=progress)
    net.save(folder)
    net.save_compact(folder)
    record = {
        "samples": len(X),
        **stats,
        "collect_seconds": collect_s,
        "fit_seconds": time.perf_counter() - t0,
        "train_mse": hist.train_mse,
        "val_mse": hist.val_mse,
        "constant_val_mse": hist.constant_val_mse,
    }
    (folder / "history.json").write_text(json.dumps(record, indent=2))
    return net, record


# Configuration keys a resumed run may change (they do not change what is learned).
RESUMABLE_CHANGES = ("checkpoint_every",)


def check_resume(
    out: Path, cfg: TrainConfig, lower_from: Path | None, extend: bool = False
) -> None:
    """Refuses ``--resume`` with another configuration than the run's (``train.json``): a
    different budget, seed or reward would silently mix two runs.

    Raises:
        CheckpointError: naming the first differing key and both values.
    """
    path = out / "train.json"
    if not path.exists():
        return
    try:
        prev = json.loads(path.read_text())
        old = prev["config"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"corrupt {path}: {e}") from None
    new = dc.asdict(cfg)
    for key, value in new.items():
        if key in RESUMABLE_CHANGES or key not in old:
            continue
        a = list(old[key]) if isinstance(old[key], list | tuple) else old[key]
        b = list(value) if isinstance(value, list | tuple) else value
        if extend and key == "steps_per_layer" and all(y >= x for x, y in zip(a, b)):
            continue
        if a != b:
            raise CheckpointError(
                f"--resume with {key} = {b} but {out} was trained with {key} = {a}; use the "
                f"run's settings (--extend to give finished layers more steps), or a new --out"
            )
    old_lower = prev.get("lower_from")
    if (str(lower_from) if lower_from else None) != old_lower and old_lower is not None:
        raise CheckpointError(
            f"--resume with --lower-from {lower_from} but {out} was trained on {old_lower}"
        )


def _check_extend(out: Path, cfg: TrainConfig, layers) -> None:
    """Refuses to extend a layer that a finished higher layer was trained on."""
    for k in sorted(set(layers)):
        done = out / f"layer{k}" / "done.json"
        if not done.exists() or json.loads(done.read_text())["steps"] >= cfg.steps_per_layer[k - 1]:
            continue
        above = [j for j in (1, 2, 3) if j > k and (out / f"layer{j}" / "done.json").exists()]
        if above:
            raise CheckpointError(
                f"--extend of layer {k}: layer {above[0]} was trained on it; extend only the top "
                "trained layer, or train into a new --out"
            )


def _write_manifest(out: Path, command: str, cfg: TrainConfig, src: Path, records: dict) -> dict:
    """``train.json``: the command, the configuration and every finished record (merged with
    the records of earlier invocations on the same folder), written atomically."""
    manifest = {
        "command": command,
        "config": dc.asdict(cfg),
        "lower_from": str(src) if src != out else None,
        "results": dict(records),
    }
    old = out / "train.json"
    if old.exists():
        try:
            prev = json.loads(old.read_text())
            merged = dict(prev.get("results", {}))
            merged.update(records)
            manifest["results"] = merged
        except (OSError, ValueError):
            pass  # unreadable: replaced (a --resume refuses it earlier, in check_resume)
    tmp = out / "train.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=2))
    tmp.replace(out / "train.json")
    return manifest


def train_pipeline(
    out: Path,
    scenario: Scenario,
    cfg: TrainConfig,
    layers=(1, 2, 3),
    resume: bool = False,
    progress: bool = True,
    command: str = "",
    lower_from: Path | None = None,
    extend: bool = False,
) -> dict:
    """Runs the requested layers in order.

    Args:
        lower_from: Training folder whose layers (and BP-Net) below the first requested layer
            are loaded frozen; default ``out`` itself. E.g. layer 3 without shaping on top of
            another run's layers 1-2.
        extend: Resume, and continue finished layers whose budget grew (only the top trained
            layer: the layers above one were trained on it).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    src = Path(lower_from) if lower_from is not None else out
    resume = resume or extend
    if resume:
        check_resume(out, cfg, src if src != out else None, extend)
    if extend:
        _check_extend(out, cfg, layers)
    lower: dict = {}
    records: dict = {}
    _write_manifest(out, command, cfg, src, records)  # train.json describes what runs
    for layer in sorted(set(layers)):
        if layer not in (1, 2, 3):
            raise ValueError(f"unknown layer {layer}; layers are 1, 2, 3")
        # Layers below the one being trained are loaded frozen (trained here, or from src).
        for k in range(1, layer):
            if k not in lower:
                own = k in layers or src == out  # this run's own files
                lower[k] = load_layer_policy(
                    (out if k in layers else src) / f"layer{k}", trust_pickle=own
                )
                if src != out and k not in layers:  # make ``out`` a complete policy folder
                    pol = lower[k].policy if hasattr(lower[k], "policy") else lower[k]
                    save_policy(pol, out / f"layer{k}" / "policy")
        if layer == 3 and cfg.shaping and "bpnet" not in lower:
            if src != out and 2 not in layers and (src / "bpnet").exists():
                lower["bpnet"] = BpNet.load(src / "bpnet")
            else:
                lower["bpnet"], records["bpnet"] = train_bpnet(
                    out, scenario, cfg, lower, resume, progress
                )
        records[f"layer{layer}"] = train_layer(
            layer, out, scenario, cfg, lower, resume, progress, extend
        )
        _write_manifest(out, command, cfg, src, records)
        from rl.baselines import write_run_curve

        write_run_curve(out, "ours")  # every layer on one axis of environment steps
    manifest = _write_manifest(out, command, cfg, src, records)
    from rl.plots import plot_curves

    plot_curves(out)
    return manifest

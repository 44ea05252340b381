"""One trained policy of a run — a layer of ``ours``, a stage of CL, or HRL — from a fresh
model or its newest checkpoint to the selected model, with SB3 callbacks for the validation
curve and the checkpoints. :func:`train_stage` is the one stage loop of every method.

Stage folder (``DIR/NAME``): ``model.zip`` (the selected model: the best validated with
``select_best``, else the last), ``policy.{pt,json}`` (its policy alone: the files that ship),
``final.zip`` (the last model, resumable), ``curve.csv``, ``checkpoints/`` (model + replay
buffer every ``checkpoint_every`` steps, 3 kept), ``best_model.zip`` + ``best.json`` and
``done.json`` (written when the stage finished; resume skips it)."""

import dataclasses as dc
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from drake_mm.config import Scenario
from rl.layers import frozen
from rl.learn.checkpoints import BestModel, load_checkpoint, save_atomic, save_checkpoint
from rl.learn.config import TrainConfig
from rl.learn.runfiles import read_curve, write_curve
from rl.learn.stop import STOP, TrainingInterrupted
from rl.learn.validation import eval_scenes, evaluate_layer
from rl.policy_io import check_recorded, params_hash, save_policy


@dc.dataclass
class StageSpec:
    """One trained policy of a pipeline (a layer of ``ours``, a stage of CL, or HRL).

    Attributes:
        name: Its folder below the run folder (``layer1``, ``stage2``, ``hrl``).
        index: Validation semantics (:func:`rl.learn.validation.evaluate_layer`, its
            ``selection_key``): 1 counts reaching the IK region, 2 a grasp, 3 a grasp ranked
            by its grasp time.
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


def duration(seconds: float) -> str:
    """``42 s``, ``17 min``, ``2.5 h``."""
    seconds = max(0.0, float(seconds))
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


class StageRun:
    """What the callbacks of one stage's training share: its validation curve (rows, file,
    best model), the clock and the progress bar.

    Args:
        rows: The curve so far (a resumed stage's rows up to its checkpoint).
        resumed_at: The checkpoint's step when resuming (None: a fresh start).
        wall_before: Wall time of the earlier invocations (a resume continues the clock).
    """

    def __init__(
        self,
        spec: StageSpec,
        folder: Path,
        eval_env,
        scenes,
        rows: list[dict],
        resumed_at: int | None,
        wall_before: float,
    ):
        self.spec, self.folder, self.eval_env, self.scenes = spec, folder, eval_env, scenes
        self.rows, self.wall_before = rows, wall_before
        self.start_steps = resumed_at or 0
        self.best = BestModel(folder, spec.index, resumed_at)
        self.bar: Any = None
        self.t0 = time.perf_counter()

    def validate(self, model, steps: int, wall_s: float) -> dict:
        """Validates ``model`` at ``steps``: a curve row (written), offered as the best, one
        log line with the rate and the stage's and pipeline's ETA."""
        spec = self.spec
        t_val = time.perf_counter()
        res = evaluate_layer(self.eval_env, frozen(model), self.scenes, spec.index)
        step_s = (time.perf_counter() - t_val) / max(1, res["steps"])
        row = {
            "steps": steps,
            "success": res["success"],
            "return": res["return"],
            "manip_time": res["manip_time"],
            "wall_s": self.wall_before + wall_s,
        }
        self.rows.append(row)
        write_curve(self.folder / "curve.csv", self.rows)
        self.best.offer(model, row)
        trained = steps - self.start_steps
        line = (
            f"{spec.label}: step {steps}/{spec.budget}, validation success "
            f"{row['success']:.2f}, return {row['return']:.3g}"
        )
        if trained > 0 and wall_s > 0:
            rate = trained / wall_s
            before, pipeline_total = spec.pipeline
            ahead = (pipeline_total - before - steps) / rate
            ahead += spec.after(step_s) if spec.after is not None else 0.0
            line += (
                f", {rate:.0f} steps/s, ETA {duration((spec.budget - steps) / rate)}"
                f" (pipeline {duration(ahead)})"
            )
        if self.bar is not None:
            self.bar.write(line)
        else:
            print(line)
        sys.stdout.flush()
        return row


class ValidationCallback(BaseCallback):
    """Advances the progress bar every step and validates every ``every`` steps (a curve row,
    the best model, TensorBoard's ``eval/success`` and ``eval/return``)."""

    def __init__(self, run: StageRun, every: int):
        super().__init__()
        self.run, self.every = run, every

    def _on_step(self) -> bool:
        if self.run.bar is not None:
            self.run.bar.update(1)
        if self.num_timesteps % self.every == 0:
            wall_s = time.perf_counter() - self.run.t0
            row = self.run.validate(self.model, self.num_timesteps, wall_s)
            self.logger.record("eval/success", row["success"])
            self.logger.record("eval/return", row["return"])
        return True


class CheckpointCallback(BaseCallback):
    """Model + replay buffer every ``every`` steps, taken at the end of the rollout, i.e. after
    that step's transition is in the buffer (SB3's own CheckpointCallback saves one transition
    short), so a resumed run has every transition taken; stops the training at the next step
    once a stop is requested (:data:`rl.learn.stop.STOP`)."""

    def __init__(self, folder: Path, every: int, start_steps: int):
        super().__init__()
        self.folder, self.every = folder, every
        self.next = (start_steps // every + 1) * every

    def _on_step(self) -> bool:
        return not STOP.requested

    def _on_rollout_end(self) -> None:
        if self.num_timesteps >= self.next:
            save_checkpoint(self.model, self.folder)
            self.next += self.every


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

    Raises:
        TrainingInterrupted: SIGINT / SIGTERM while it trained (a checkpoint was written).
    """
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
        load_checkpoint(folder / "checkpoints", env, spec.label, spec.algo, spec.attach)
        if resume
        else None
    )
    if resume and ckpt is None:
        print(f"{spec.label}: no checkpoint to resume from; training it from step 0")
    wall_before = 0.0
    if ckpt is not None:
        model, start_steps = ckpt
        rows = [r for r in read_curve(folder / "curve.csv") if r["steps"] <= start_steps]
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
    resumed_at = start_steps if ckpt is not None else None
    run = StageRun(spec, folder, eval_env, scenes, rows, resumed_at, wall_before)
    if not rows:
        run.validate(model, 0, 0.0)
    callbacks = CallbackList(
        [
            CheckpointCallback(folder / "checkpoints", cfg.checkpoint_every, start_steps),
            ValidationCallback(run, cfg.eval_every),
        ]
    )
    remaining = total - start_steps
    if remaining > 0:
        if progress and sys.stderr.isatty():
            run.bar = tqdm(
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
            if run.bar is not None:
                run.bar.close()
                run.bar = None
        if STOP.requested:
            path = save_checkpoint(model, folder / "checkpoints")
            raise TrainingInterrupted(
                f"train: stopped by {STOP.signal_name} in {spec.label} at step "
                f"{model.num_timesteps}; checkpoint {path.name} written, continue with --resume"
            )
    train_s = time.perf_counter() - run.t0
    if rows[-1]["steps"] != model.num_timesteps:  # the last model is always a candidate
        run.validate(model, model.num_timesteps, train_s)
    if remaining > 0:  # the last validation reaches TensorBoard too (SB3 dumps per episode)
        model.logger.record("eval/success", rows[-1]["success"])
        model.logger.record("eval/return", rows[-1]["return"])
        model.logger.dump(model.num_timesteps)
    save_atomic(model, folder / "final.zip")
    save_checkpoint(model, folder / "checkpoints")  # where --extend continues from
    for k, h in frozen_hashes.items():
        if params_hash(spec.frozen[k]) != h:
            raise RuntimeError(f"frozen model {k} changed while training {spec.label}")
    selected = rows[-1]
    if cfg.select_best and run.best.row is not None:
        selected = run.best.row
        check_recorded(run.best.path)
        model = spec.algo.load(run.best.path, device="cpu")
        if spec.attach is not None:
            spec.attach(model)
    save_atomic(model, folder / "model.zip")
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


__all__ = [
    "CheckpointCallback",
    "StageRun",
    "StageSpec",
    "ValidationCallback",
    "duration",
    "keep_eval_mode",
    "train_stage",
]

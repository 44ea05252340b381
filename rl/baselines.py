"""The learning baselines of the paper (Section V-B): HRL and CL, one policy for all actions.

Both act on the same state and full action as ``ours`` (s_obj, s_arm; a_base, a_arm, a_grasp)
and learn from the paper's extrinsic rewards only (no BP-Net shaped term, no ``wait`` term):

* **HRL** (``hrl``): one hybrid-action SAC policy (:class:`rl.hybrid.HybridSAC`) over all
  actions at once, on the sum of eqs. (2), (4), (6), for as many environment steps as all
  layers of ``ours`` together.
* **CL** (``cl``): three stages with the layers' step budgets, a new policy from scratch in
  each, its action space growing — a_base; a_base + a_grasp; all three (the actions not yet
  introduced are held: arm still, no grasp) — and each stage's extrinsic reward added when its
  action is: (2); (2) + (4); (2) + (4) + (6). The previous stage's frozen Q-function guides
  exploration as a *boosting prior* (BHyRL, Jauhri et al. 2022): the new critic is
  Q_prior(s, a restricted to the previous stage's actions) + a learned residual, so the new
  actor starts out maximising what the previous stage learned (see :mod:`rl.hybrid`).

Layer 2 of ``ours`` starts grasp-averse (its grasp would otherwise end almost every
exploration episode before the base arrives); the grasp heads of HRL and CL start with the
same initial grasp probability (:func:`rl.hybrid.grasp_logit_bias`), so the comparison
differs in the layering only.

Run folder (``drake-mm train --method hrl|cl --out DIR``): ``DIR/hrl/`` or
``DIR/stage{1,2,3}/`` with the files of a layer of ``ours`` (model.zip, policy.pt/json,
curve.csv, checkpoints/, done.json), ``DIR/train.json``, ``DIR/curve.csv`` (every stage on one
axis of environment steps) and ``DIR/tb/``.
"""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from drake_mm.config import Scenario
from rl.envs import TERMS, PreGraspEnv

# The extrinsic terms of eqs. (2), (4), (6), in the order rl.envs.TERMS lists them.
STAGE_TERMS = {1: TERMS[:4], 2: TERMS[:6], 3: TERMS[:8]}
assert STAGE_TERMS[3][-4:] == ("grasp_ik", "no_grasp", "arm_grasp", "arm_collision")
STAGE_ACTIONS = {1: "a_base", 2: "a_base + a_grasp", 3: "a_base + a_arm + a_grasp"}


class StageEnv(gym.Env):
    """One policy's view of the robot in a CL stage (3: also HRL): the full observation, the
    actions introduced so far, the extrinsic rewards of those actions.

    Actions: stage 1 (v, omega); stage 2 (v, omega, grasp); stage 3 the full action (v, omega,
    a_arm, grasp). The grasp entry is the environment's (grasp when (a + 1) / 2 > tau_grasp).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(self, env: PreGraspEnv, stage: int):
        super().__init__()
        if stage not in STAGE_TERMS:
            raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
        self.env, self.stage = env, stage
        self.n_arm = len(env.arm_joints)
        self.terms = STAGE_TERMS[stage]
        self.observation_space = env.observation_space
        self.dim = {1: 2, 2: 3, 3: 3 + self.n_arm}[stage]
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.dim,), dtype=np.float32)

    def full_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=float).ravel()
        n = self.dim
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"stage {self.stage} action must be {n} finite numbers, got {a.tolist()}"
            )
        if self.stage == 1:
            return np.r_[a, np.zeros(self.n_arm), -1.0]
        if self.stage == 2:
            return np.r_[a[:2], np.zeros(self.n_arm), a[2]]
        return a

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(self.full_action(action))
        reward = self.env.rw.scale * float(sum(info["terms"][t] for t in self.terms))
        return obs, reward, terminated, truncated, info


def to_prior(stage: int):
    """Maps a stage's action batch to the previous stage's (for its Q as the prior)."""
    import torch as th

    if stage == 2:
        return lambda a: a[:, :2]
    if stage == 3:
        return lambda a: th.cat([a[:, :2], a[:, -1:]], dim=1)
    raise ValueError(f"stage {stage} has no previous stage")


def stage_names(method: str) -> list[str]:
    """Folders of a method's trained policies, in training order."""
    return {"hrl": ["hrl"], "cl": ["stage1", "stage2", "stage3"]}.get(
        method, ["layer1", "layer2", "layer3"]
    )


def stage_budgets(method: str, steps_per_layer: list[int]) -> list[int]:
    """Environment steps per trained policy: HRL gets all layers' steps at once."""
    return [sum(steps_per_layer)] if method == "hrl" else list(steps_per_layer)


def _specs(method: str, out: Path, scenario: Scenario, cfg, models: dict):
    """The StageSpecs of HRL (one) or CL (three); ``models`` receives each trained stage (the
    next stage's prior)."""
    from rl.hybrid import HybridSAC, PriorQ, grasp_logit_bias
    from rl.train import StageSpec

    bias = grasp_logit_bias(cfg.grasp_bias, scenario.rewards.tau_grasp)
    budgets = stage_budgets(method, cfg.steps_per_layer)
    total = sum(budgets)
    stages = [3] if method == "hrl" else [1, 2, 3]
    specs = []
    for i, (name, stage, budget) in enumerate(zip(stage_names(method), stages, budgets)):
        lr = cfg.arm_learning_rate if (method == "cl" and stage == 3) else cfg.learning_rate
        kwargs = {
            "policy": "MlpPolicy",
            "learning_rate": lr,
            "gamma": cfg.gamma,
            "batch_size": cfg.batch_size,
            "learning_starts": cfg.learning_starts,
            "train_freq": cfg.train_freq,
            "gradient_steps": cfg.gradient_steps,
            "buffer_size": cfg.buffer_size,
            "policy_kwargs": {
                "net_arch": list(cfg.net_arch),
                "hybrid": stage > 1,
                "grasp_bias": bias if stage > 1 else 0.0,
            },
            "tensorboard_log": str(out / "tb"),
            "seed": cfg.seed + 10 * (i + 1),
            "device": "cpu",
            "verbose": 0,
        }

        def make_env(stage=stage):
            env = PreGraspEnv(scenario, noise_scale=cfg.noise_scale, arm_joints=cfg.arm_joints)
            return StageEnv(env, stage)

        attach = None
        frozen = {}
        if method == "cl" and stage > 1:
            prev = stage_names(method)[i - 1]

            def attach(model, prev=prev, stage=stage):
                model.prior = PriorQ(models[prev], to_prior(stage))

            frozen = {prev: _FrozenCritic(models, prev)}
        specs.append(
            StageSpec(
                name=name,
                index=stage,
                budget=budget,
                make_env=make_env,
                algo=HybridSAC,
                model_kwargs=kwargs,
                label=f"{method} {name}" if method == "cl" else "hrl",
                frozen=frozen,
                attach=attach,
                pipeline=(sum(budgets[:i]), total),
            )
        )
    return specs


class _FrozenCritic:
    """The previous stage's model (its critic is the prior), looked up when hashed: it is
    loaded only once its stage has trained."""

    def __init__(self, models: dict, name: str):
        self.models, self.name = models, name

    @property
    def policy(self):
        return self.models[self.name].policy


def load_stage_model(folder: Path, method: str, name: str, models: dict):
    """A trained stage's selected model (``model.zip``) with its prior re-attached from the
    stages below (already in ``models``). SB3's zip goes through pickle: this reads only the
    files the training run itself wrote into ``folder`` (as resuming does); policies for acting
    load from ``policy.pt`` / ``policy.json`` (:class:`SinglePolicy`)."""
    from rl.errors import CheckpointError
    from rl.hybrid import HybridSAC, PriorQ

    path = folder / name / "model.zip"
    if not path.exists():
        raise CheckpointError(f"stage model missing: {path}")
    try:
        model = HybridSAC.load(path, device="cpu")
    except Exception as e:
        raise CheckpointError(f"corrupt stage model {path}: {e}") from None
    names = stage_names(method)
    i = names.index(name)
    if method == "cl" and i > 0:
        model.prior = PriorQ(models[names[i - 1]], to_prior(i + 1))
    return model


def train_baseline(
    method: str,
    out: Path,
    scenario: Scenario,
    cfg,
    resume: bool = False,
    progress: bool = True,
    command: str = "",
    extend: bool = False,
) -> dict:
    """Trains HRL or CL into ``out`` (resumable like ``ours``); returns the manifest."""
    from rl.train import _write_manifest, check_resume, train_stage

    if method not in ("hrl", "cl"):
        raise ValueError(f"train_baseline trains hrl or cl, not {method!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    resume = resume or extend
    if resume:
        check_resume(out, cfg, None, extend)
    models: dict = {}
    records: dict = {}
    _write_manifest(out, command, cfg, out, records)
    for spec in _specs(method, out, scenario, cfg, models):
        records[spec.name] = train_stage(spec, out, scenario, cfg, resume, progress, extend)
        models[spec.name] = load_stage_model(out, method, spec.name, models)
        _write_manifest(out, command, cfg, out, records)
        write_run_curve(out, method)
    manifest = _write_manifest(out, command, cfg, out, records)
    from rl.plots import plot_curves

    plot_curves(out)
    return manifest


def write_run_curve(out: Path, method: str) -> Path:
    """``out/curve.csv``: every stage's validation rows on one axis of environment steps
    (``global_steps``; the stages trained one after another), with the stage's name."""
    import csv

    from rl.train import _read_curve

    rows, offset = [], 0
    for name in stage_names(method):
        stage_rows = _read_curve(out / name / "curve.csv")
        for r in stage_rows:
            rows.append({"stage": name, "global_steps": offset + r["steps"], **r})
        done = out / name / "done.json"
        if done.exists():
            offset += int(json.loads(done.read_text())["steps"])
        elif stage_rows:
            offset += stage_rows[-1]["steps"]
    path = out / "curve.csv"
    tmp = path.with_name(".curve.csv.tmp")
    fields = ["stage", "global_steps", "steps", "success", "return", "manip_time", "wall_s"]
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
    return path


class SinglePolicy:
    """The trained single policy of HRL or CL (the last stage) acting on the full env.

    Raises:
        CheckpointError: missing or damaged files.
    """

    def __init__(self, folder: str | Path, method: str, trust_pickle: bool = False):
        from rl.errors import CheckpointError
        from rl.layers import frozen
        from rl.train import load_layer_policy

        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise CheckpointError(f"policy folder not found: {self.folder}")
        name = stage_names(method)[-1]
        policy = load_layer_policy(self.folder / name, trust_pickle=trust_pickle)
        self.pi = frozen(policy)
        n = int(policy.action_space.shape[0]) - 3
        if n not in (3, 6):
            raise CheckpointError(
                f"{self.folder}/{name} acts on {n + 3} dimensions; expected a full action"
            )
        self.arm_joints = n

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.pi(np.asarray(obs, np.float32)), -1.0, 1.0)


__all__ = [
    "STAGE_TERMS",
    "SinglePolicy",
    "StageEnv",
    "stage_budgets",
    "stage_names",
    "to_prior",
    "train_baseline",
    "write_run_curve",
]

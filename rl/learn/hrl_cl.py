"""Training HRL and CL (Section V-B; :mod:`rl.hrl_cl` tells what they are) with the stage loop
of every method (:func:`rl.learn.stage.train_stage`).

Run folder (``drake-mm train --method hrl|cl --out DIR``): ``DIR/hrl/`` or
``DIR/stage{1,2,3}/`` with the files of a stage (model.zip, policy.pt/json, curve.csv,
checkpoints/, done.json), ``DIR/train.json``, ``DIR/curve.csv`` (every stage on one axis of
environment steps) and ``DIR/tb/``.
"""

from pathlib import Path

from drake_mm.config import Scenario
from rl.envs import PreGraspEnv
from rl.errors import CheckpointError
from rl.hrl_cl import StageEnv, stage_budgets, stage_names
from rl.hybrid import HybridSAC, PriorQ, grasp_logit_bias
from rl.learn.config import TrainConfig
from rl.learn.runfiles import check_resume, write_manifest, write_run_curve
from rl.learn.stage import StageSpec, train_stage
from rl.policy_io import check_recorded
from rl.repro.plots import plot_curves


def to_prior(stage: int):
    """Maps a stage's action batch to the previous stage's (for its Q as the prior)."""
    import torch as th

    if stage == 2:
        return lambda a: a[:, :2]
    if stage == 3:
        return lambda a: th.cat([a[:, :2], a[:, -1:]], dim=1)
    raise ValueError(f"stage {stage} has no previous stage")


def _specs(method: str, out: Path, scenario: Scenario, cfg: TrainConfig, models: dict):
    """The StageSpecs of HRL (one) or CL (three); ``models`` receives each trained stage (the
    next stage's prior)."""
    bias = grasp_logit_bias(cfg.grasp_bias, scenario.rewards.tau_grasp)
    budgets = stage_budgets(method, cfg.steps_per_layer)
    total = sum(budgets)
    stages = [3] if method == "hrl" else [1, 2, 3]
    specs = []
    for i, (name, stage, budget) in enumerate(zip(stage_names(method), stages, budgets)):
        lr = cfg.arm_learning_rate if (method == "cl" and stage == 3) else cfg.learning_rate
        kwargs = cfg.sac_kwargs(
            learning_rate=lr,
            learning_starts=cfg.learning_starts,
            seed=cfg.seed + 10 * (i + 1),
            out=out,
        )
        kwargs["policy_kwargs"] = {
            "net_arch": list(cfg.net_arch),
            "hybrid": stage > 1,
            "grasp_bias": bias if stage > 1 else 0.0,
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
    path = folder / name / "model.zip"
    if not path.exists():
        raise CheckpointError(f"stage model missing: {path}")
    check_recorded(path)
    try:
        model = HybridSAC.load(path, device="cpu")
    except Exception as e:
        raise CheckpointError(f"corrupt stage model {path}: {e}") from None
    names = stage_names(method)
    i = names.index(name)
    if method == "cl" and i > 0:
        model.prior = PriorQ(models[names[i - 1]], to_prior(i + 1))
    return model


def train_hrl_cl(
    method: str,
    out: Path,
    scenario: Scenario,
    cfg: TrainConfig,
    resume: bool = False,
    progress: bool = True,
    command: str = "",
    extend: bool = False,
) -> dict:
    """Trains HRL or CL into ``out`` (resumable like ``ours``); returns the manifest."""
    if method not in ("hrl", "cl"):
        raise ValueError(f"train_hrl_cl trains hrl or cl, not {method!r}")
    cfg.validate()  # before any work
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    resume = resume or extend
    if resume:
        check_resume(out, cfg, None, extend, scenario)
    models: dict = {}
    records: dict = {}
    write_manifest(out, command, cfg, out, records, scenario)
    for spec in _specs(method, out, scenario, cfg, models):
        records[spec.name] = train_stage(spec, out, scenario, cfg, resume, progress, extend)
        models[spec.name] = load_stage_model(out, method, spec.name, models)
        write_manifest(out, command, cfg, out, records, scenario)
        write_run_curve(out, method)
    manifest = write_manifest(out, command, cfg, out, records, scenario)
    plot_curves(out)
    return manifest


__all__ = ["load_stage_model", "to_prior", "train_hrl_cl"]

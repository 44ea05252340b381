"""The layered training of ``ours``: L1 SAC pi_base -> L2 pi_grasp (SAC hybrid head) -> BP-Net
-> L3 SAC pi_arm, each layer trained with the ones below it frozen.

Run folder (``--out DIR``): ``DIR/train.json`` (command, configuration, per-layer results,
written last), ``DIR/layer{1,2,3}/`` (the stage folders of :mod:`rl.learn.stage`),
``DIR/bpnet/`` (BP-Net's weights, standardisation and training history), ``DIR/curve.csv``
(every layer on one axis of environment steps), ``DIR/curves.png`` and ``DIR/tb/``.

Layer 2 uses a *hybrid head*: SAC outputs a grasp score a in [-1, 1] and the robot grasps when
(a + 1) / 2 > tau_grasp (0.8). This is the paper's HyRL treatment of the binary action with its
tau_grasp threshold, keeps the off-policy sample efficiency of SAC and the same machinery as the
other layers; a DQN head would ignore tau_grasp and explore the episode-ending action with
epsilon-greedy coin flips.
"""

import dataclasses as dc
import json
import time
from pathlib import Path

from drake_mm.config import Scenario
from rl.bpnet import BpNet, collect_pairs, collect_pairs_parallel, fit_seconds
from rl.errors import CheckpointError
from rl.layers import check_policy_spaces, frozen
from rl.learn.config import TrainConfig
from rl.learn.runfiles import check_extend, check_resume, write_manifest, write_run_curve
from rl.learn.stage import StageSpec, train_stage
from rl.learn.stop import STOP, TrainingInterrupted
from rl.policy_io import load_layer_policy, params_hash, save_policy
from rl.registration import make_env
from rl.registration import make_layer_env as registered_layer_env
from rl.repro.plots import plot_curves


def grasp_averse(model, bias: float) -> None:
    """Starts the layer-2 actor with its grasp score's mean at tanh(bias) (about -0.9): the
    grasp ends the episode, and an unbiased initial policy (P(grasp) ~ 24 % per step under
    tau_grasp = 0.8) would almost never let the frozen pi_base reach the IK region during
    exploration. The standard deviation is unchanged, so grasps are still explored."""
    import torch

    with torch.no_grad():
        model.actor.mu.bias.fill_(bias)


def make_layer_env(layer: int, scenario: Scenario, cfg: TrainConfig, lower: dict):
    """The environment layer ``layer`` trains in, on the frozen layers (and BP-Net) below,
    under the run's execution rules (the registered environments' factory)."""
    return registered_layer_env(
        layer,
        frozen(lower[1]) if layer >= 2 else None,
        frozen(lower[2]) if layer >= 3 else None,
        lower.get("bpnet") if layer == 3 else None,
        **cfg.layer_env_kwargs(scenario),
    )


def bpnet_seconds(cfg: TrainConfig, step_seconds: float) -> float:
    """About how long BP-Net's stage takes: its episodes at ``step_seconds`` per environment
    step (the validation's rate) on ``cfg.workers`` processes, and the fit (timed batches)."""
    collect = cfg.bpnet_samples * step_seconds / max(1, cfg.workers)
    return collect + fit_seconds(cfg.bpnet_samples, cfg.bpnet_epochs)


def layer_spec(layer: int, out: Path, scenario: Scenario, cfg: TrainConfig, lower: dict):
    """The :class:`StageSpec` of one layer of ``ours``."""
    from stable_baselines3 import SAC

    kwargs = cfg.sac_kwargs(
        learning_rate=cfg.arm_learning_rate if layer == 3 else cfg.learning_rate,
        learning_starts=cfg.layer2_learning_starts if layer == 2 else cfg.learning_starts,
        seed=cfg.seed + layer,
        out=out,
    )
    kwargs["policy_kwargs"] = {"net_arch": list(cfg.net_arch)}
    total = sum(cfg.steps_per_layer)
    return StageSpec(
        name=f"layer{layer}",
        index=layer,
        budget=cfg.steps_per_layer[layer - 1],
        make_env=lambda: make_layer_env(layer, scenario, cfg, lower),
        algo=SAC,
        model_kwargs=kwargs,
        label=f"{'ours-3j' if cfg.arm_joints == 3 else 'ours'} layer {layer}",
        frozen={str(k): m for k, m in lower.items() if k in (1, 2)},
        init=(lambda m: grasp_averse(m, cfg.grasp_bias)) if layer == 2 else None,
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
    spec = layer_spec(layer, out, scenario, cfg, lower)
    record = train_stage(spec, out, scenario, cfg, resume, progress, extend)
    record["layer"] = layer
    return record


@dc.dataclass(frozen=True)
class FrozenLayers:
    """The BP-Net data workers' recipe (picklable): the environment, and layers 1-2 loaded
    from their policy files, checked against the parameters the pipeline holds."""

    scenario: Scenario
    noise_scale: float
    folders: tuple[str, str]
    hashes: tuple[str, str]
    execution: str = "none"

    @classmethod
    def of(
        cls, scenario: Scenario, noise_scale: float, folders, policies, execution: str = "none"
    ) -> "FrozenLayers":
        """The recipe for layers 1-2 in ``folders``, as the caller holds them (``policies``)."""
        (f1, f2), (p1, p2) = folders, policies
        hashes = (params_hash(p1), params_hash(p2))
        return cls(scenario, noise_scale, (str(f1), str(f2)), hashes, execution)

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
        return make_env(self.scenario, self.noise_scale, execution=self.execution), *policies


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
    :func:`rl.bpnet.collect_pairs_parallel`), which load layers 1-2 from ``out/layer{1,2}``.
    ``history.json``, written last, marks a finished BP-Net (``--resume`` keeps it).

    Raises:
        TrainingInterrupted: SIGINT / SIGTERM during the collection or the fit (nothing of
            BP-Net written; ``--resume`` starts it again), or while its files were written
            (then written whole: ``--resume`` goes on with layer 3).
    """
    folder = out / "bpnet"
    if resume and (folder / "history.json").exists():
        return BpNet.load(folder), json.loads((folder / "history.json").read_text())
    phase = ["data collection"]

    def check() -> None:
        if STOP.requested:
            raise TrainingInterrupted(
                f"train: stopped by {STOP.signal_name} in BP-Net's {phase[0]}; nothing of "
                "BP-Net written, continue with --resume"
            )

    with STOP.armed():
        (folder / "history.json").unlink(missing_ok=True)  # an earlier BP-Net's, if any
        t0 = time.perf_counter()
        files = [out / f"layer{k}" / "policy.json" for k in (1, 2)]
        if cfg.workers > 1 and all(f.exists() for f in files):
            source = FrozenLayers.of(
                scenario,
                cfg.noise_scale,
                [out / "layer1", out / "layer2"],
                [lower[1], lower[2]],
                cfg.execution,
            )
            X, Y, stats = collect_pairs_parallel(
                source, cfg.bpnet_samples, cfg.seed + 1000, cfg.workers, progress, check=check
            )
        else:
            env = make_env(scenario, cfg.noise_scale, execution=cfg.execution)
            pi_base, pi_grasp = frozen(lower[1]), frozen(lower[2])
            X, Y, stats = collect_pairs(
                env, pi_base, pi_grasp, cfg.bpnet_samples, cfg.seed + 1000, progress, check=check
            )
        collect_s = time.perf_counter() - t0
        net = BpNet(seed=cfg.seed)
        t0 = time.perf_counter()
        phase[0] = "fit"
        hist = net.fit(X, Y, epochs=cfg.bpnet_epochs, seed=cfg.seed, progress=progress, check=check)
        check()
        # A signal from here on lets the files be written whole first.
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
        tmp = folder / "history.json.tmp"
        tmp.write_text(json.dumps(record, indent=2))
        tmp.replace(folder / "history.json")
    if STOP.requested:
        raise TrainingInterrupted(
            f"train: stopped by {STOP.signal_name} after BP-Net was written to {folder}; "
            "continue with --resume"
        )
    return net, record


def _check_lower_from(src: Path, needed: list[int]) -> None:
    """Raises ValueError unless ``src`` (``--lower-from``) is a training run or policy folder
    with the layers ``needed`` from it."""
    hint = "give the --out folder of a `drake-mm train` run, or a policy folder"
    if not src.is_dir():
        what = "a file" if src.exists() else "missing"
        raise ValueError(f"train: --lower-from {src} is {what}, not a training run; {hint}")
    for k in needed:
        layer = src / f"layer{k}"
        if not any((layer / f).is_file() for f in ("policy.json", "model.zip", "policy.zip")):
            raise ValueError(
                f"train: --lower-from {src} is not a training run or policy folder (no "
                f"layer{k}/ with policy.json); {hint}"
            )


def _check_not_replacing(out: Path, k: int, policy, src: Path) -> None:
    """Raises ValueError where ``out`` already holds a layer ``k`` policy other than
    ``policy`` (``--lower-from src``'s): copying src's in would destroy a trained layer."""
    folder = out / f"layer{k}"
    if not (folder / "policy.json").is_file():
        return
    try:
        held = load_layer_policy(folder)
    except CheckpointError as e:
        raise ValueError(
            f"train: {folder} holds a layer {k} that cannot be read ({e}); training on "
            f"--lower-from {src}'s would replace it. Give another --out, or move it away"
        ) from None
    held = held.policy if hasattr(held, "policy") else held
    if params_hash(held) != params_hash(policy):
        raise ValueError(
            f"train: {folder} holds a layer {k} of its own, not the one of --lower-from {src}; "
            f"training on --lower-from's would replace it. Give another --out, or train on "
            f"{out}'s own layers (without --lower-from)"
        )


def _load_lower_from(src: Path, k: int):
    """Layer ``k`` of another run (``--lower-from``), for acting only: its policy.pt +
    policy.json; the run's SB3 zips go through pickle and are refused with how to convert
    them (``train`` has no ``--trust-pickle``)."""
    folder = src / f"layer{k}"
    try:
        return load_layer_policy(folder)
    except CheckpointError:
        zips = [z for z in ("model.zip", "policy.zip") if (folder / z).exists()]
        if (folder / "policy.json").exists() or not zips:
            raise
        raise CheckpointError(
            f"train: --lower-from {src}: {folder} has only SB3 {zips[0]} (pickle, which can run "
            f"code when loaded), which train does not load from another run; convert it with "
            f"`drake-mm export-policy {src}` (add --trust-pickle there only if you trust "
            "those files), then run train again"
        ) from None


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
    """Runs the requested layers in order; returns the manifest (``train.json``).

    Args:
        lower_from: Training folder whose layers (and BP-Net) below the first requested layer
            are loaded frozen; default ``out`` itself. E.g. layer 3 without shaping on top of
            another run's layers 1-2.
        extend: Resume, and continue finished layers whose budget grew (only the top trained
            layer: the layers above one were trained on it).
    """
    cfg.validate()  # before any work
    out = Path(out)
    src = Path(lower_from) if lower_from is not None else out
    for layer in layers:
        if layer not in (1, 2, 3):
            raise ValueError(f"unknown layer {layer}; layers are 1, 2, 3")
    # The layers below the top trained one that come from another run (--lower-from).
    from_src: list[int] = []
    if src != out:
        from_src = [k for k in range(1, max(layers, default=1)) if k not in layers]
        _check_lower_from(src, from_src)
    out.mkdir(parents=True, exist_ok=True)
    resume = resume or extend
    if resume:
        check_resume(out, cfg, src if src != out else None, extend, scenario)
    if extend:
        check_extend(out, cfg, layers)
    lower: dict = {}
    for k in from_src:  # loaded (and checked) before any training
        lower[k] = _load_lower_from(src, k)
        check_policy_spaces(lower[k], f"layer{k}", cfg.arm_joints, src / f"layer{k}")
        pol = lower[k].policy if hasattr(lower[k], "policy") else lower[k]
        _check_not_replacing(out, k, pol, src)
        save_policy(pol, out / f"layer{k}" / "policy")  # ``out``: a complete policy folder
    records: dict = {}
    write_manifest(out, command, cfg, src, records, scenario)  # train.json describes what runs
    world = cfg.training_scenario(scenario)  # the world the layers train in (alpha2, rules)
    for layer in sorted(set(layers)):
        if layer not in (1, 2, 3):
            raise ValueError(f"unknown layer {layer}; layers are 1, 2, 3")
        # Layers below the one being trained are loaded frozen (trained here, or from src).
        for k in range(1, layer):
            if k not in lower:
                own = k in layers or src == out  # this run's own files
                lower[k] = load_layer_policy(
                    (out if k in layers else src) / f"layer{k}", run_files=own
                )
                if src != out and k not in layers:  # make ``out`` a complete policy folder
                    pol = lower[k].policy if hasattr(lower[k], "policy") else lower[k]
                    save_policy(pol, out / f"layer{k}" / "policy")
        if layer == 3 and cfg.shaping and "bpnet" not in lower:
            if src != out and 2 not in layers and (src / "bpnet").exists():
                lower["bpnet"] = BpNet.load(src / "bpnet")
            else:
                lower["bpnet"], records["bpnet"] = train_bpnet(
                    out, world, cfg, lower, resume, progress
                )
        records[f"layer{layer}"] = train_layer(
            layer, out, world, cfg, lower, resume, progress, extend
        )
        write_manifest(out, command, cfg, src, records, scenario)
        write_run_curve(out, "ours")  # every layer on one axis of environment steps
    manifest = write_manifest(out, command, cfg, src, records, scenario)
    plot_curves(out)
    return manifest


__all__ = [
    "FrozenLayers",
    "bpnet_seconds",
    "layer_spec",
    "make_layer_env",
    "train_bpnet",
    "train_layer",
    "train_pipeline",
]

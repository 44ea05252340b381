"""``drake-mm`` subcommands of the learning side — ``train``, ``sweep``, ``report``,
``show-policy``, ``fig6`` and ``export-policy`` — registered with the foundation's CLI through
the ``drake_mm.commands`` entry point."""

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from drake_mm.cli import (
    MAX_EPISODES,
    NOISE_HELP,
    TRUST_PICKLE_HELP,
    CliError,
    _add_scenario_flags,
    _positive_int,
    _scenario,
    _scene_index,
    add_recording_flags,
    check_output,
    check_recording_outputs,
    episodes_int,
    finish_recording,
    noise_flag,
    open_meshcat,
    seed_int,
)


def _sim_episodes(text: str) -> int:
    """``report --sim-episodes``: 0 (no sim-to-sim section) or a number of episodes."""
    return 0 if text.strip() == "0" else episodes_int(text)


def train_config(args):
    """The TrainConfig of ``train``'s (and ``sweep``'s) flags, checked."""
    from rl.learn.config import TrainConfig

    method = getattr(args, "method", "ours")
    arm_joints = getattr(args, "arm_joints", None)
    if method == "ours-3j":
        if arm_joints not in (None, 3):
            raise CliError("train: --method ours-3j moves 3 arm joints; drop --arm-joints 6")
        arm_joints = 3
    arm_joints = 6 if arm_joints is None else arm_joints
    execution = getattr(args, "execution", None) or ""  # "": the method's default
    cfg = TrainConfig(
        seed=args.seed,
        arm_joints=arm_joints,
        shaping=not getattr(args, "no_shaping", False),
        method="ours" if method == "ours-3j" else method,
        execution=execution,
        layer3_pregrasp=bool(getattr(args, "layer3_pregrasp", False)),
    )
    levers = ("layer1_reach", "layer2_wait_robust", "layer2_grasp_success", "layer2_veto_penalty")
    for lever in levers:
        value = getattr(args, lever, None)  # None: TrainConfig's default
        if value is not None:
            setattr(cfg, lever, bool(value))
    if getattr(args, "alpha2_scale", None) is not None:
        cfg.alpha2_scale = args.alpha2_scale
    if getattr(args, "alpha6_scale", None) is not None:
        cfg.alpha6_scale = args.alpha6_scale
    if getattr(args, "layer2_veto_scale", None) is not None:
        cfg.layer2_veto_scale = args.layer2_veto_scale
    if getattr(args, "ent_coef_init", None) is not None:
        cfg.ent_coef_init = args.ent_coef_init
    if getattr(args, "layer1_shaping", None) is not None:
        cfg.layer1_shaping = args.layer1_shaping
    if getattr(args, "layer1_headroom", None) is not None:
        cfg.layer1_headroom = args.layer1_headroom
    if getattr(args, "layer1_hold", None) is not None:
        cfg.layer1_hold = args.layer1_hold
    elif not cfg.layer1_reach:
        cfg.layer1_hold = 0  # the hold goes on past the reach: without the reach, none
    if getattr(args, "train_without", None) is not None:
        text = args.train_without.strip()
        cfg.train_without = [] if text == "none" else [r.strip() for r in text.split(",")]
    if args.steps_per_layer:
        try:
            steps = [int(x) for x in args.steps_per_layer.split(",")]
        except ValueError:
            raise CliError(
                f"--steps-per-layer must be N or N1,N2,N3, got {args.steps_per_layer!r}"
            ) from None
        cfg.steps_per_layer = steps * 3 if len(steps) == 1 else steps
        if len(cfg.steps_per_layer) != 3 or min(cfg.steps_per_layer) < 1:
            raise CliError("--steps-per-layer must be one or three positive integers")
    if getattr(args, "bpnet_samples", None) is not None:
        cfg.bpnet_samples = args.bpnet_samples
    if getattr(args, "checkpoint_every", None) is not None:
        if args.checkpoint_every < 1:
            raise CliError("--checkpoint-every must be a positive number of steps")
        cfg.checkpoint_every = args.checkpoint_every
    for flag in ("eval_every", "eval_episodes", "learning_starts"):
        value = getattr(args, flag, None)
        if value is not None:
            if value < (0 if flag == "learning_starts" else 1):
                raise CliError(f"--{flag.replace('_', '-')} must be a positive integer")
            setattr(cfg, flag, value)
    for flag in ("train_freq", "gradient_steps", "batch_size"):  # ranges: cfg.validate()
        value = getattr(args, flag, None)
        if value is not None:
            setattr(cfg, flag, value)
    return cfg


def default_workers() -> int:
    """``train``'s default ``--workers``: up to two of the cores this process may use (SAC's
    small networks gain little from more threads; BP-Net's data collection gains from more
    processes, which ``--workers`` gives)."""
    import os

    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, min(2, cores))


def cmd_train(args) -> int:
    import shlex

    import torch

    from rl.learn.hrl_cl import train_hrl_cl
    from rl.learn.pipeline import train_pipeline

    check_output("--out", args.out, folder=True)
    scenario = _scenario(args)
    try:
        layers = tuple(int(x) for x in args.layers.split(","))
    except ValueError:
        raise CliError(
            f"--layers must be a comma-separated subset of 1,2,3, got {args.layers!r}"
        ) from None
    from drake_mm.distributed import cap_workers

    # Torch threads and BP-Net processes: no more than the cores this process may use.
    args.workers = cap_workers(args.workers if args.workers is not None else default_workers())
    cfg = train_config(args)
    cfg.workers = args.workers
    torch.set_num_threads(cfg.workers)
    if args.method in ("hrl", "cl"):
        ours_only = {
            "--layers": args.layers != "1,2,3",
            "--no-shaping": args.no_shaping,
            "--lower-from": bool(args.lower_from),
            "--bpnet-samples": args.bpnet_samples is not None,
        }
        for flag, given in ours_only.items():
            if given:
                raise CliError(
                    f"train: {flag} is for the layered methods, not --method {args.method}"
                )
    command = "drake-mm " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if args.method in ("hrl", "cl"):
        manifest = train_hrl_cl(
            args.method,
            Path(args.out),
            scenario,
            cfg,
            resume=args.resume,
            command=command,
            extend=args.extend,
        )
    else:
        manifest = train_pipeline(
            Path(args.out),
            scenario,
            cfg,
            layers,
            resume=args.resume,
            command=command,
            lower_from=Path(args.lower_from) if args.lower_from else None,
            extend=args.extend,
        )
    for name, rec in manifest["results"].items():
        if "final_success" in rec:
            print(
                f"{name}: final validation success {rec['final_success']:.2f}, "
                f"selected step {rec.get('selected_step')} "
                f"(success {rec.get('selected_success', rec['final_success']):.2f}), "
                f"90 % of final after {rec['steps_to_90pct_of_final']} steps, "
                f"{rec['env_steps_per_s'] or 0:.0f} env steps/s"
            )
    print(f"wrote {args.out}/train.json")
    return 0


def cmd_sweep(args) -> int:
    from drake_mm.distributed import check_engine
    from rl.repro.sweep import SWEEP_METHODS, parse_seeds, sweep

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in SWEEP_METHODS]
    if unknown or not methods:
        raise CliError(f"sweep: --methods takes {', '.join(SWEEP_METHODS)}; got {args.methods!r}")
    if len(set(methods)) != len(methods):
        raise CliError(f"sweep: --methods names a method twice: {args.methods!r}")
    try:
        seeds = parse_seeds(args.seeds)
        check_engine(args.engine)
    except ValueError as e:
        raise CliError(f"sweep: {e}") from None
    if args.address and args.engine != "ray":
        raise CliError("sweep: --address joins a Ray cluster; add --engine ray")
    if args.cpus_per_trial < 1:
        raise CliError(f"sweep: --cpus-per-trial must be >= 1, got {args.cpus_per_trial}")
    args.seed = 0
    cfg = train_config(args)  # checks the budget flags once, before any trial starts
    check_output("--out", args.out, folder=True)
    _scenario(args)  # and the scenario
    common: list[str] = []
    for flag in (
        "steps_per_layer",
        "checkpoint_every",
        "eval_every",
        "eval_episodes",
        "learning_starts",
        "train_freq",
        "gradient_steps",
        "batch_size",
    ):
        value = getattr(args, flag)
        if value is not None:
            common += [f"--{flag.replace('_', '-')}", str(value)]
    for flag in ("scenario_file", "scenario_name", "scenario_text"):
        value = getattr(args, flag)
        if value is not None:
            common += [f"--{flag.replace('_', '-')}", str(value)]
    per_method = {m: list(common) for m in methods}
    if args.bpnet_samples is not None:
        for m in ("ours", "ours-3j"):
            if m in per_method:
                per_method[m] += ["--bpnet-samples", str(args.bpnet_samples)]
    record = sweep(
        methods,
        seeds,
        Path(args.out),
        engine=args.engine,
        address=args.address,
        cpus_per_trial=args.cpus_per_trial,
        allow_unauthenticated_ray=args.allow_unauthenticated_ray,
        train_flags=per_method,
        steps_per_layer=cfg.steps_per_layer,
        collect_only=args.collect_only,
    )
    failed = [
        n
        for n, t in record["trials"].items()
        if t["status"] not in ("ok", "done before", "not finished")
    ]
    for m, per_seed in record["final_success"].items():
        values = ", ".join(f"seed {s}: {v['final_success']:.2f}" for s, v in per_seed.items())
        print(f"{m}: final validation success {values}")
    print(f"wrote {args.out}/sweep.json, curves.csv, fig5.png")
    if failed:
        print(f"drake-mm sweep: {len(failed)} trial(s) did not finish: {', '.join(failed)}")
        return 1
    return 0


def cmd_report(args) -> int:
    import shlex

    import torch

    from rl.repro.report import report

    torch.set_num_threads(1)
    for flag in ("episodes", "study_episodes", "fig6_episodes", "workers"):
        if getattr(args, flag) < 1:
            raise CliError(f"report: --{flag.replace('_', '-')} must be >= 1")
    from drake_mm.distributed import cap_workers

    args.workers = cap_workers(args.workers)
    from rl.policy import RESULTS

    learning = Path(args.learning) if args.learning else RESULTS / "learning"
    if args.learning and not learning.is_dir():
        raise CliError(f"report: --learning {learning} is not a folder")
    check_output("--out", args.out, folder=True)
    if learning.is_dir():
        from rl.repro.report import learning_numbers

        learning_numbers(learning)  # a malformed curve or done.json: an error before any run
    command = "drake-mm " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    path = report(
        Path(args.out),
        _scenario(args),
        episodes=args.episodes,
        seed=args.seed,
        study_episodes=args.study_episodes,
        fig6_episodes=args.fig6_episodes,
        sim_episodes=args.sim_episodes,
        learning=learning,
        workers=args.workers,
        quick=args.quick,
        command=command,
        progress=not args.quiet,
    )
    print(f"wrote {path}")
    return 0


def cmd_show_policy(args) -> int:
    import torch

    from drake_mm.evaluation import noise_scale
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.scenes import sample_scenes
    from drake_mm.viz.recording import Extras, LegendEntry, record_episodes

    torch.set_num_threads(1)
    spec = get_method(args.method)
    if not spec.takes_policy:
        raise CliError(f"show-policy: {args.method!r} is not a learned method; use show-plan")
    check_recording_outputs(args)
    scenario = _scenario(args)
    mc = MethodContext(
        scenario=scenario,
        noise_scale=noise_scale(args.noise),
        policy=args.policy,
        trust_pickle=args.trust_pickle,
    )
    if spec.check is not None:
        spec.check(mc)
    runner: Any = spec.build(mc)  # a registry method with trace() (and irm_slice())
    scene = sample_scenes(scenario.sampler, args.scene + 1, args.seed)[args.scene]
    trace = runner.trace(scene, args.seed)
    print(
        f"{spec.name} on scene {args.scene} of seed {args.seed}: {trace.outcome()}, navigation "
        f"{trace.nav_time:.1f} s ({len(trace.base_poses) - 1} steps), manipulation "
        + ("-" if not trace.success else f"{trace.manip_time:.1f} s")
    )
    if trace.predicted_pose is not None:
        print(
            f"  BP-Net predicted grasp base pose (ghost): "
            f"{np.round(trace.predicted_pose, 3).tolist()}; reached "
            f"{np.round(trace.base_poses[-1], 3).tolist()}"
        )
    meshcat = open_meshcat(args)
    title = f"drake-mm show-policy: {spec.name} on scene {args.scene} of seed {args.seed}"
    extras = Extras(
        lines=[
            f"Policy: {runner.policy.folder} "
            f"({runner.policy.arm_joints} arm joints moved while driving)."
        ],
        entries=[
            LegendEntry("", "RGB triads (x red, y green, z blue): grasp frames, TCP, arm base")
        ],
    )
    _, page = record_episodes(
        scenario, [trace], meshcat, title=title, extras=extras, speed=args.speed
    )
    finish_recording(meshcat, args, page, [trace], runner.env.station)
    return 0


def cmd_fig6(args) -> int:
    import torch

    from rl.policy import RESULTS
    from rl.repro.fig6 import fig6

    torch.set_num_threads(1)
    check_output("--out", args.out, folder=True)
    scenario = _scenario(args)
    policies = {
        "without r_arm^s": Path(args.no_shaping_policy or RESULTS / "policy-noshaping"),
        "with r_arm^s": Path(args.policy or RESULTS / "policy"),
    }
    rec = fig6(
        policies, scenario, Path(args.out), args.episodes, args.seed, progress=not args.quiet
    )
    for label, s in rec["policies"].items():
        print(
            f"{label}: {s['used']} of {s['episodes']} episodes; TCP to target (m) at "
            f"T_M-5..T_M: {list(reversed(s['tcp_to_target_m']))}; grasp time left (s): "
            f"{list(reversed(s['grasp_time_s']))}"
        )
    print(f"wrote {args.out}/fig6.png and fig6.json")
    return 0


def cmd_export_policy(args) -> int:
    from rl.policy_io import check_recorded, load_layer, load_policy, save_policy

    if args.onnx:
        import torch

        from rl.onnx_export import export_onnx
        from rl.policy import DEFAULT_POLICY

        torch.set_num_threads(1)
        if args.folder and args.policy and Path(args.folder) != Path(args.policy):
            raise CliError("export-policy: give the policy folder once (FOLDER or --policy)")
        folder = Path(args.folder or args.policy or DEFAULT_POLICY)
        check_output("--onnx", args.onnx, folder=True)
        for f in export_onnx(folder, args.onnx, _scenario(args)):
            print(f"wrote {f}")
        return 0
    if not args.folder:
        raise CliError("export-policy: give the folder of SB3 zips to convert (or --onnx OUT)")
    folder = Path(args.folder)
    if not folder.is_dir():
        raise CliError(f"export-policy: {folder} is not a folder")
    if args.method in ("hrl", "cl"):
        from rl.hrl_cl import stage_names
        from rl.hybrid import HybridSAC

        names = stage_names(args.method)
    else:
        if args.model != "model":
            raise CliError("export-policy: --model final is for --method hrl or cl")
        names = ["layer1", "layer2", "layer3"]
    for name in names:
        stage = folder / name
        zip_path = stage / f"{args.model}.zip"
        if not zip_path.exists() and (stage / "policy.json").exists():
            # A format-1 policy file (its spec not covered by the hash): converted as it is.
            policy = load_policy(stage / "policy.json", legacy=True)
            print(f"wrote {save_policy(policy, stage / 'policy')}")
            continue
        if args.method == "ours" and not zip_path.exists():
            zip_path = stage / "policy.zip"
        if not zip_path.exists():
            raise CliError(f"export-policy: {stage / (args.model + '.zip')} is missing")
        if not args.trust_pickle:  # SB3's zips go through pickle: only the run's own files
            check_recorded(zip_path)
        if args.method in ("hrl", "cl"):
            model = HybridSAC.load(zip_path, device="cpu")
        else:
            model = load_layer(zip_path)
        policy = model.policy if hasattr(model, "policy") else model
        print(f"wrote {save_policy(policy, stage / 'policy')}")
    return 0


def add_budget_flags(p: argparse.ArgumentParser) -> None:
    """The budget and validation flags of ``train`` (``sweep`` passes them to its trials)."""
    p.add_argument(
        "--steps-per-layer", help="N for every layer, or N1,N2,N3 (default 60000,20000,100000)"
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        help="environment steps between checkpoints (model + replay buffer; default 5000); "
        "SIGINT / SIGTERM also write one before stopping",
    )
    p.add_argument("--bpnet-samples", type=int, help="BP-Net training pairs (default 200000)")
    p.add_argument(
        "--eval-every", type=int, help="environment steps between validations (default 2000)"
    )
    p.add_argument(
        "--eval-episodes", type=int, help="validation scenes per validation (default 50)"
    )
    p.add_argument(
        "--learning-starts",
        type=int,
        help="steps of random exploration before SAC's first update (default 1000; "
        "layer 2 of ours starts at once)",
    )
    for flag, text in (
        ("--train-freq", "environment steps between SAC's rounds of gradient updates (default 1)"),
        ("--gradient-steps", "SAC gradient updates per round (default 1)"),
        ("--batch-size", "SAC's minibatch size (default 256)"),
    ):
        p.add_argument(flag, type=int, help=text)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Adds ``train``, ``sweep``, ``report``, ``show-policy``, ``fig6`` and ``export-policy``
    to the ``drake-mm`` subcommands."""
    tr = sub.add_parser(
        "train",
        help="train a learned method: ours / ours-3j (layers pi_base, pi_grasp, BP-Net, pi_arm), "
        "hrl (one hybrid policy) or cl (curriculum of three stages)",
    )
    tr.add_argument(
        "--method",
        choices=["ours", "ours-3j", "hrl", "cl"],
        default="ours",
        help="what to train (default ours; ours-3j = --arm-joints 3)",
    )
    tr.add_argument("--layers", default="1,2,3", help="layers of ours to train (default 1,2,3)")
    add_budget_flags(tr)
    tr.add_argument("--seed", type=seed_int, default=0)
    tr.add_argument(
        "--arm-joints",
        type=int,
        choices=[3, 6],
        default=None,
        help="joints pi_arm moves while driving: 6 (default, 'ours') or 3 (the paper, 'ours-3j')",
    )
    tr.add_argument(
        "--no-shaping", action="store_true", help="train pi_arm without the BP-Net reward (7)"
    )
    tr.add_argument(
        "--execution",
        choices=["ours", "none"],
        default=None,
        help="the execution the layers train (and are then evaluated) under: ours (default: "
        "the scenario's execution rules, pi_grasp deciding every grasp) or none (the paper's: "
        "every action carried out as decided; the default for hrl and cl)",
    )
    tr.add_argument(
        "--layer1-reach",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="layer 1's episode ends at the first robust grasp pose, |IK| paid there once "
        "(default on; --no-layer1-reach: the paper's eq. (2), |IK| paid every step)",
    )
    tr.add_argument(
        "--layer2-wait-robust",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="layer 2's wait penalty from the first robust grasp pose on (default on; "
        "--no-layer2-wait-robust: from the second step inside the IK set)",
    )
    tr.add_argument(
        "--layer2-grasp-success",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="layer 2's grasp reward +alpha4 for a grasp that succeeds, -alpha4 for one that "
        "fails (default on; --no-layer2-grasp-success: eq. (4), alpha4 |IK|)",
    )
    tr.add_argument(
        "--layer2-veto-penalty",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="under --execution ours, layer 2 pays -alpha4 for a grasp decision the grasp check "
        "vetoes, so pi_grasp decides where the grasp is robust itself (default on; the "
        "levers README's levers 6 and 7)",
    )
    tr.add_argument(
        "--alpha2-scale",
        type=float,
        default=None,
        help="the layers of ours train with the table-collision penalty rewards.alpha2 times "
        "this (default 3; 1: the scenario's, the paper's -1e5, as it is)",
    )
    tr.add_argument(
        "--alpha6-scale",
        type=float,
        default=None,
        help="layer 3 trains with the arm-collision penalty rewards.alpha6 times this "
        "(default 3; 1: the scenario's, the paper's -5e4, as it is)",
    )
    tr.add_argument(
        "--layer2-veto-scale",
        type=float,
        default=None,
        help="under --execution ours with the veto penalty, layer 2 pays this times alpha4 "
        "for a grasp decision the check vetoes (default 1: what a failed grasp costs)",
    )
    tr.add_argument(
        "--layer1-shaping",
        type=float,
        default=None,
        metavar="C",
        help="layer 1's reward gains C x the potential-based shaping toward the nearest IRM "
        "base pose robust by execution.sigmas (rl/reach.py; builds and caches the IRM on first "
        "use; default 0: none)",
    )
    tr.add_argument(
        "--layer1-hold",
        type=int,
        default=None,
        metavar="K",
        help="layer 1's episode goes on K steps after the first robust base pose, a collision "
        "in them paying alpha2, so that pi_base learns to keep clear of the table where "
        "pi_grasp drives on (default 3, none with --no-layer1-reach; 0: it ends at that pose)",
    )
    tr.add_argument(
        "--layer1-headroom",
        type=float,
        default=None,
        metavar="H",
        help="layer 1's action space is [-(1+H), 1+H] per component, clipped to the "
        "environment's [-1, 1], so that SAC reaches the speed and turn limits with its mean "
        "short of the squashing's bound (0 to 1; default 0.15; 0: none, the paper's)",
    )
    tr.add_argument(
        "--train-without",
        metavar="RULES",
        default=None,
        help="under --execution ours, the scenario's execution rules the layers train without "
        "(ours adds them on top at execution), comma-separated, or none (default "
        "final_servo,base_lookahead,arm_guard: the levers README's lever 7)",
    )
    tr.add_argument(
        "--ent-coef-init",
        type=float,
        default=None,
        help="initial value of SAC's automatically tuned entropy coefficient, every layer "
        "(default 1, SB3's)",
    )
    tr.add_argument(
        "--layer3-pregrasp",
        action="store_true",
        help="layer 3's rewards (6), (7) toward the IK solutions' pre-grasp configurations, 5 cm "
        "back along the approach, for grasp_motion.path pregrasp (default: toward the solutions)",
    )
    tr.add_argument(
        "--lower-from",
        metavar="DIR",
        help="load the frozen lower layers (and BP-Net) from another training folder",
    )
    tr.add_argument("--out", default="runs/train")
    tr.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="cores to use: torch threads, and processes that collect BP-Net's data (default: "
        "up to 2 of the available cores; capped at the usable cores, with a note). A run is "
        "reproducible for a fixed count; a --resume keeps the run's count",
    )
    tr.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run from its last checkpoints",
    )
    tr.add_argument(
        "--extend",
        action="store_true",
        help="--resume, and continue finished layers to a larger --steps-per-layer",
    )
    _add_scenario_flags(tr)
    tr.set_defaults(func=cmd_train)

    sw = sub.add_parser(
        "sweep",
        help="train every (method, seed) as one trial, on Ray or one after another; "
        "curves over seeds and the paper's Fig. 5",
    )
    sw.add_argument(
        "--methods", default="ours,hrl,cl", help="ours, ours-3j, hrl, cl (default ours,hrl,cl)"
    )
    sw.add_argument("--seeds", default="0-4", help="training seeds: 0-4, or 0,2,7 (default 0-4)")
    sw.add_argument(
        "--engine",
        default="ray",
        help="ray (default: a local Ray cluster, or --address) or local (one after another)",
    )
    sw.add_argument("--address", help="join this Ray cluster (auto, HOST:PORT, ray://HOST:PORT)")
    sw.add_argument(
        "--cpus-per-trial",
        type=int,
        default=1,
        help="CPUs per trial (default 1; capped at the Ray cluster's CPUs, with a note)",
    )
    from drake_mm.cli import add_ray_auth_flag

    add_ray_auth_flag(sw)
    add_budget_flags(sw)  # passed on to every trial's train
    sw.add_argument(
        "--collect-only",
        action="store_true",
        help="run no trial: write curves.csv, fig5.png and sweep.json from what exists",
    )
    sw.add_argument("--out", required=True, help="sweep folder (shared by every Ray node)")
    _add_scenario_flags(sw)
    sw.set_defaults(func=cmd_sweep)

    rp = sub.add_parser(
        "report",
        help="regenerate the paper's evaluation (Table I, Figs. 5-7, a noise study) beside "
        "the paper's numbers, with the claims that hold and those that do not",
    )
    rp.add_argument(
        "--episodes", type=episodes_int, default=2000, help="Table I scenes (default 2000)"
    )
    rp.add_argument("--seed", type=seed_int, default=0, help="scene seed (default 0)")
    rp.add_argument(
        "--study-episodes",
        type=episodes_int,
        default=200,
        help="scenes per point of Fig. 7 and the noise study (default 200)",
    )
    rp.add_argument(
        "--fig6-episodes", type=episodes_int, default=500, help="Fig. 6 episodes (default 500)"
    )
    rp.add_argument(
        "--sim-episodes",
        type=_sim_episodes,
        default=100,
        help="Table I's first scenes simulated in Drake's Simulator for the sim-to-sim "
        f"section (default 100; 0: none; at most {MAX_EPISODES})",
    )
    rp.add_argument(
        "--learning",
        default=None,
        help="a drake-mm sweep folder for Fig. 5 (default results/learning)",
    )
    rp.add_argument("--workers", type=int, default=2, help="evaluation processes (default 2)")
    rp.add_argument("--quick", action="store_true", help="the same pipeline on a few scenes")
    rp.add_argument("--quiet", action="store_true", help="no progress bars")
    rp.add_argument("--out", required=True)
    _add_scenario_flags(rp)
    rp.set_defaults(func=cmd_report)

    spo = sub.add_parser("show-policy", help="animate one episode of the layered policy")
    spo.add_argument("--seed", type=seed_int, default=0)
    spo.add_argument("--scene", type=_scene_index, default=0)
    spo.add_argument(
        "--method", default="ours", help="learned method (ours, ours-3j, ...; default ours)"
    )
    spo.add_argument("--policy", help="policy folder (default: the method's shipped policy)")
    spo.add_argument("--noise", type=noise_flag, default="paper", help=NOISE_HELP)
    spo.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)
    add_recording_flags(spo)
    _add_scenario_flags(spo)
    spo.set_defaults(func=cmd_show_policy)

    f6 = sub.add_parser(
        "fig6", help="Fig. 6: end-effector poses at T_M - x with and without the shaped reward"
    )
    f6.add_argument("--policy", help="policy trained with r_arm^s (default: results/policy)")
    f6.add_argument(
        "--no-shaping-policy",
        help="policy whose pi_arm was trained without r_arm^s (default: results/policy-noshaping)",
    )
    f6.add_argument("--episodes", type=episodes_int, default=500)
    f6.add_argument("--seed", type=seed_int, default=2, help="scene seed (not an evaluation seed)")
    f6.add_argument("--out", required=True)
    f6.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_scenario_flags(f6)
    f6.set_defaults(func=cmd_fig6)

    ex = sub.add_parser(
        "export-policy",
        help="convert a trusted folder's SB3 .zip layers to policy.pt + policy.json, or "
        "(--onnx OUT) write a policy as ONNX graphs for onnxruntime",
    )
    ex.add_argument(
        "folder",
        nargs="?",
        help="policy folder with layer1..3 (SB3 model.zip or policy.zip; with --onnx: "
        "policy.pt + policy.json)",
    )
    ex.add_argument("--policy", help="policy folder for --onnx (default: the shipped ours)")
    ex.add_argument(
        "--method",
        choices=["ours", "hrl", "cl"],
        default="ours",
        help="the folder's layout: ours (layer1..3, default), hrl (hrl/) or cl (stage1..3/)",
    )
    ex.add_argument(
        "--model",
        choices=["model", "final"],
        default="model",
        help="convert the kept model.zip (default) or the last model final.zip (hrl, cl)",
    )
    ex.add_argument("--onnx", metavar="OUTDIR", help="write layer{1,2,3}.onnx + composite.json")
    ex.add_argument(
        "--trust-pickle",
        action="store_true",
        help="convert SB3 zips that no training run recorded (pickle: they can run code "
        "when loaded; only for files you trust)",
    )
    _add_scenario_flags(ex)
    ex.set_defaults(func=cmd_export_policy)

"""The ``drake-mm`` command line.

Every subcommand takes the same scenario flags (file -> named child -> inline text):
``--scenario-file``, ``--scenario-name``, ``--scenario-text``. Errors print one line naming the
problem and exit with status 2.
"""

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from drake_mm.config import Scenario, ScenarioError, load_scenario


class CliError(Exception):
    """A user error reported as one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise CliError(f"{self.prog}: {message}")


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def _add_scenario_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("scenario")
    g.add_argument("--scenario-file", help="YAML scenario file")
    g.add_argument("--scenario-name", help="named child of the scenario file's root")
    g.add_argument("--scenario-text", help="inline YAML applied last")


def _scenario(args) -> Scenario:
    return load_scenario(args.scenario_file, args.scenario_name, args.scenario_text)


def _base_pose_flag(p: argparse.ArgumentParser, default=None) -> None:
    p.add_argument(
        "--base-pose",
        nargs=3,
        type=_finite_float,
        metavar=("X", "Y", "THETA"),
        default=default,
        required=default is None,
        help="base frame pose in the world: x (m), y (m), yaw (rad)",
    )
    p.add_argument(
        "--object-yaw",
        type=_finite_float,
        default=0.0,
        metavar="PSI",
        help="object yaw on the table (rad), default 0",
    )


def _check_base_clear(station, base_pose) -> None:
    """Raises CliError if the base footprint itself overlaps the table."""
    from drake_mm.collision import CollisionChecker

    checker = CollisionChecker(station)
    checker.set_positions(station.full_q(base_pose, station.scenario.arm.tucked))
    bad = [c for c in checker.contacts() if c.category in ("base-table", "base-object")]
    if bad:
        x, y, th = base_pose
        raise CliError(
            f"base pose ({x:g}, {y:g}, {th:g}) puts the base inside the table ({bad[0]})"
        )


def _fmt_matrix(X: np.ndarray) -> str:
    return "\n".join("    [" + ", ".join(f"{v: .6f}" for v in row) + "]" for row in X)


def _finish_meshcat(meshcat, args) -> None:
    """Writes the recording (``--html``) or keeps the server up until Enter (unless
    ``--no-wait``)."""
    from drake_mm.viz import write_html

    if args.html:
        path = write_html(meshcat, args.html)
        print(f"wrote Meshcat recording {path} (open it in a browser; no server needed)")
    elif not args.no_wait:
        print(f"Meshcat at {meshcat.web_url()} - press Enter (or Ctrl-C) to quit")
        try:
            input()
        except (EOFError, KeyboardInterrupt):
            pass


def cmd_ik(args) -> int:
    from drake_mm.ik_set import IkSetSolver
    from drake_mm.station import make_station

    station = make_station(_scenario(args))
    base_pose = np.array(args.base_pose)
    _check_base_clear(station, base_pose)
    ik = IkSetSolver(station).compute(base_pose, (0.0, 0.0, args.object_yaw))
    if args.json:
        print(json.dumps(ik.to_json()))
        return 0
    print(
        f"IK set at base pose {base_pose.tolist()} (object yaw {args.object_yaw}): "
        f"|IK| = {ik.count}"
    )
    print("X_WA (UR5e DH base frame in world):")
    print(_fmt_matrix(ik.X_WA))
    for g in ik.grasps:
        print(f"grasp {g.name}: {len(g.solutions)} solution(s), {len(g.rejected)} rejected")
        for q in g.solutions:
            print("    q = [" + ", ".join(f"{v: .4f}" for v in q) + "]")
        for r in g.rejected:
            print("    rejected [" + ", ".join(f"{v: .3f}" for v in r.q) + f"]: {r.reason}")
    return 0


def cmd_fk(args) -> int:
    from drake_mm.kinematics import Kinematics
    from drake_mm.station import make_station

    station = make_station(_scenario(args))
    fk = Kinematics(station).fk(np.array(args.base_pose), np.array(args.q))
    if args.json:
        print(
            json.dumps(
                {"X_WA": fk.X_WA.tolist(), "X_WF": fk.X_WF.tolist(), "X_WT": fk.X_WT.tolist()}
            )
        )
        return 0
    for name, X in (
        ("X_WA (arm DH base)", fk.X_WA),
        ("X_WF (flange)", fk.X_WF),
        ("X_WT (TCP)", fk.X_WT),
    ):
        print(f"{name}:")
        print(_fmt_matrix(X))
    return 0


def cmd_show(args) -> int:
    from drake_mm.ik_set import IkSetSolver
    from drake_mm.station import make_station
    from drake_mm.viz import animate_configurations, start_meshcat

    scenario = _scenario(args)
    meshcat = start_meshcat(args.port)
    station = make_station(scenario, meshcat)
    base_pose = np.array(args.base_pose)
    _check_base_clear(station, base_pose)
    object_pose = (0.0, 0.0, args.object_yaw)
    ik = IkSetSolver(station).compute(base_pose, object_pose)
    tucked = np.asarray(scenario.arm.tucked)
    frames = [station.full_q(base_pose, tucked, object_pose)]
    frames += [station.full_q(base_pose, q, object_pose) for q in ik.all_solutions()]
    animate_configurations(station, frames, seconds_per_frame=args.seconds_per_solution)
    print(
        f"|IK| = {ik.count} at base pose {base_pose.tolist()}; "
        f"{len(frames)} frames (tucked, then each IK solution)"
    )
    for g in ik.grasps:
        print(f"  {g.name}: {len(g.solutions)} solution(s)")
    _finish_meshcat(meshcat, args)
    return 0


def cmd_irm(args) -> int:
    from optimization.irm import cache_path, load_or_build_irm

    scenario = _scenario(args)
    irm = load_or_build_irm(scenario, rebuild=args.rebuild)
    counts = irm.total_counts
    print(f"IRM {cache_path(scenario)}")
    print(f"  grid: {irm.grid}; {irm.cells_total} cells evaluated, {len(irm)} with |IK| > 0")
    print(
        f"  |IK| histogram (1..): {np.bincount(counts)[1:].tolist()}; "
        f"per grasp: {dict(zip(irm.grasp_names, (irm.counts > 0).sum(axis=0).tolist()))}"
    )
    print(f"  build time {irm.build_seconds:.1f} s")
    return 0


def cmd_evaluate(args) -> int:
    from drake_mm.evaluation import EvaluationConfig, evaluate

    scenario = _scenario(args)
    cfg = EvaluationConfig(
        methods=args.methods.split(","),
        episodes=args.episodes,
        seed=args.seed,
        noise=args.noise,
        replan=not args.no_replan,
        workers=args.workers,
        policy=args.policy,
    )
    summary = evaluate(cfg, scenario, args.out, progress=not args.quiet)
    from drake_mm.evaluation import table_markdown

    print(table_markdown(summary), end="")
    print(f"wrote {args.out}/summary.json, episodes.csv, table.md")
    return 0


def cmd_show_plan(args) -> int:
    from drake_mm.scenes import sample_scenes
    from drake_mm.station import make_station
    from drake_mm.viz import start_meshcat
    from optimization.irm import load_or_build_irm
    from optimization.planners import PLANNERS, PlanningContext
    from optimization.show import show_episode

    if args.method.lower() not in PLANNERS:
        raise CliError(f"unknown method {args.method!r}; known: {', '.join(PLANNERS)}")
    scenario = _scenario(args)
    irm = load_or_build_irm(scenario)
    meshcat = start_meshcat(args.port)
    station = make_station(scenario, meshcat)
    ctx = PlanningContext.create(station, irm)
    scene = sample_scenes(scenario.sampler, args.scene + 1, args.seed)[args.scene]
    ep = show_episode(ctx, args.method.lower(), scene, replan=not args.no_replan)
    print(
        f"{args.method.upper()} on scene {args.scene} of seed {args.seed}: "
        f"{'success' if ep.success else 'failure (' + ep.failure + ')'}, "
        f"navigation {ep.nav_time:.1f} s, manipulation {ep.manip_time:.1f} s, "
        f"{ep.replans} re-plan(s)"
    )
    for k, plan in enumerate(ep.plans):
        print(
            f"  plan {k}: base goal {np.round(plan.base_goal, 3).tolist()}, "
            f"|IK| {plan.expected_ik}, path {plan.path.time:.1f} s"
        )
    _finish_meshcat(meshcat, args)
    return 0


def cmd_train(args) -> int:
    import shlex

    import torch

    from rl.train import TrainConfig, train_pipeline

    torch.set_num_threads(1)
    scenario = _scenario(args)
    try:
        layers = tuple(int(x) for x in args.layers.split(","))
    except ValueError:
        raise CliError(
            f"--layers must be a comma-separated subset of 1,2,3, got {args.layers!r}"
        ) from None
    cfg = TrainConfig(seed=args.seed)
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
    if args.bpnet_samples is not None:
        cfg.bpnet_samples = args.bpnet_samples
    command = "drake-mm " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    manifest = train_pipeline(
        Path(args.out), scenario, cfg, layers, resume=args.resume, command=command
    )
    for name, rec in manifest["results"].items():
        if name.startswith("layer"):
            print(
                f"{name}: final evaluation success {rec['final_success']:.2f}, "
                f"90 % of it after {rec['steps_to_90pct_of_final']} steps, "
                f"{rec['env_steps_per_s'] or 0:.0f} env steps/s"
            )
    print(f"wrote {args.out}/train.json")
    return 0


def cmd_show_policy(args) -> int:
    import torch

    from drake_mm.scenes import sample_scenes
    from drake_mm.viz import start_meshcat
    from rl.envs import PreGraspEnv
    from rl.policy import DEFAULT_POLICY, LayeredPolicy
    from rl.show import show_policy_episode

    torch.set_num_threads(1)
    scenario = _scenario(args)
    folder = Path(args.policy) if args.policy else DEFAULT_POLICY
    policy = LayeredPolicy(folder)
    meshcat = start_meshcat(args.port)
    env = PreGraspEnv(scenario, noise_scale=0.0 if args.noise == "none" else 1.0)
    scene = sample_scenes(scenario.sampler, args.scene + 1, args.seed)[args.scene]
    res = show_policy_episode(env, policy, scene, meshcat, folder / "bpnet")
    status = "success" if res["success"] else "failure"
    manip = "-" if res["manip_time"] is None else f"{res['manip_time']:.1f} s"
    print(
        f"ours on scene {args.scene} of seed {args.seed}: {status}, navigation "
        f"{res['nav_time']:.1f} s ({res['steps']} steps), manipulation {manip}"
    )
    if res["bpnet_ghost"] is not None:
        print(
            f"  BP-Net predicted grasp base pose (ghost): "
            f"{np.round(res['bpnet_ghost'], 3).tolist()}; reached "
            f"{np.round(res['final_base_pose'], 3).tolist()}"
        )
    _finish_meshcat(meshcat, args)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="drake-mm", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    ik = sub.add_parser("ik", help="IK set of a base pose (every grasp, every branch)")
    _base_pose_flag(ik)
    ik.add_argument("--json", action="store_true", help="print one JSON object")
    _add_scenario_flags(ik)
    ik.set_defaults(func=cmd_ik)

    fk = sub.add_parser("fk", help="forward kinematics: arm base, flange and TCP in the world")
    fk.add_argument(
        "--base-pose", nargs=3, type=_finite_float, required=True, metavar=("X", "Y", "THETA")
    )
    fk.add_argument(
        "--q",
        nargs=6,
        type=_finite_float,
        required=True,
        metavar=("Q1", "Q2", "Q3", "Q4", "Q5", "Q6"),
        help="UR5e joint angles (rad, official DH convention)",
    )
    fk.add_argument("--json", action="store_true")
    _add_scenario_flags(fk)
    fk.set_defaults(func=cmd_fk)

    show = sub.add_parser("show", help="the scene and an IK set in Meshcat")
    _base_pose_flag(show, default=[-0.95, 0.0, 0.0])
    show.add_argument("--html", help="write a self-contained Meshcat recording to this file")
    show.add_argument("--port", type=int, help="Meshcat port (default: first free from 7000)")
    show.add_argument("--seconds-per-solution", type=_finite_float, default=1.0)
    show.add_argument("--no-wait", action="store_true", help="exit without waiting for Enter")
    _add_scenario_flags(show)
    show.set_defaults(func=cmd_show)

    irm = sub.add_parser("irm", help="build (or load from the cache) the inverse reachability map")
    irm.add_argument("--rebuild", action="store_true", help="ignore the cache")
    _add_scenario_flags(irm)
    irm.set_defaults(func=cmd_irm)

    ev = sub.add_parser("evaluate", help="paired evaluation of methods on the same scenes")
    ev.add_argument(
        "--methods",
        default="pbp,mdi,mni,mnmm",
        help="comma-separated method names (default: pbp,mdi,mni,mnmm)",
    )
    ev.add_argument("--episodes", type=int, default=2000)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--noise", choices=["paper", "none"], default="paper")
    ev.add_argument("--no-replan", action="store_true", help="switch re-planning off")
    ev.add_argument("--workers", type=int, default=1, help="processes (use the cores)")
    ev.add_argument("--out", required=True, help="output folder")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.add_argument("--policy", help="layered policy folder for 'ours' (default: the shipped one)")
    _add_scenario_flags(ev)
    ev.set_defaults(func=cmd_evaluate)

    sp = sub.add_parser("show-plan", help="animate one planning episode in Meshcat")
    sp.add_argument("--method", required=True)
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--scene", type=int, default=0, help="index of the scene in the seed's list")
    sp.add_argument("--no-replan", action="store_true")
    sp.add_argument("--html")
    sp.add_argument("--port", type=int)
    sp.add_argument("--no-wait", action="store_true")
    _add_scenario_flags(sp)
    sp.set_defaults(func=cmd_show_plan)

    tr = sub.add_parser("train", help="layered training: pi_base, pi_grasp, BP-Net, pi_arm")
    tr.add_argument("--layers", default="1,2,3")
    tr.add_argument("--steps-per-layer", help="N for every layer, or N1,N2,N3")
    tr.add_argument("--bpnet-samples", type=int, help="BP-Net training pairs (default 200000)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", default="runs/train")
    tr.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run from its last checkpoints",
    )
    _add_scenario_flags(tr)
    tr.set_defaults(func=cmd_train)

    spo = sub.add_parser("show-policy", help="animate one episode of the layered policy")
    spo.add_argument("--seed", type=int, default=0)
    spo.add_argument("--scene", type=int, default=0)
    spo.add_argument("--policy", help="training output folder (default: the shipped policy)")
    spo.add_argument("--noise", choices=["paper", "none"], default="paper")
    spo.add_argument("--html")
    spo.add_argument("--port", type=int)
    spo.add_argument("--no-wait", action="store_true")
    _add_scenario_flags(spo)
    spo.set_defaults(func=cmd_show_policy)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from drake_mm.viz import MeshcatPortError
    from rl.errors import CheckpointError

    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except (CliError, ScenarioError, MeshcatPortError, ValueError, OSError, CheckpointError) as e:
        msg = " ".join(str(e).split())
        print(msg if msg.startswith("drake-mm") else f"drake-mm: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

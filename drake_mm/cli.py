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
from importlib.metadata import entry_points

import numpy as np

from drake_mm.config import Scenario, ScenarioError, load_scenario
from drake_mm.errors import DrakeMmError

COMMAND_GROUP = "drake_mm.commands"  # entry points: callables adding subcommands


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


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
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


def _policy_flags(values: list[str]) -> dict[str, str]:
    """``--policy [NAME=]DIR`` flags as {method: folder}; a bare DIR is for ``ours``."""
    out: dict[str, str] = {}
    for v in values:
        name, sep, folder = v.partition("=")
        name, folder = (name.strip().lower(), folder) if sep else ("ours", v)
        if not folder:
            raise CliError(f"drake-mm evaluate: --policy {v!r} names no folder")
        if name in out:
            raise CliError(f"drake-mm evaluate: --policy given twice for {name!r}")
        out[name] = folder
    return out


def cmd_evaluate(args) -> int:
    from drake_mm.evaluation import EvaluationConfig, evaluate
    from drake_mm.methods import get_bound, registered_methods

    if args.list_methods:
        for name, spec in registered_methods().items():
            print(f"{name:<10} {spec.summary}")
        bound = get_bound()
        if bound is not None:
            print(f"{bound.name:<10} (always written) {bound.summary}")
        return 0
    if not args.out:
        raise CliError("drake-mm evaluate: the following arguments are required: --out")
    scenario = _scenario(args)
    methods = args.methods.split(",") if args.methods else list(registered_methods())
    cfg = EvaluationConfig(
        methods=methods,
        episodes=args.episodes,
        seed=args.seed,
        noise=args.noise,
        replan=not args.no_replan,
        workers=args.workers,
        policies=_policy_flags(args.policy),
    )
    summary = evaluate(cfg, scenario, args.out, progress=not args.quiet)
    from drake_mm.evaluation import table_markdown

    print(table_markdown(summary), end="")
    print(f"wrote {args.out}/summary.json, episodes.csv, table.md")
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

    ev = sub.add_parser("evaluate", help="paired evaluation of methods on the same scenes")
    ev.add_argument(
        "--methods",
        help="comma-separated registered method names (default: all; see --list-methods)",
    )
    ev.add_argument(
        "--list-methods", action="store_true", help="print the registered methods and exit"
    )
    ev.add_argument("--episodes", type=_positive_int, default=2000)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument(
        "--noise",
        default="paper",
        help="paper (default), none, or a number: the scale of the paper's noise",
    )
    ev.add_argument("--no-replan", action="store_true", help="switch re-planning off")
    ev.add_argument("--workers", type=_positive_int, default=1, help="processes (use the cores)")
    ev.add_argument("--out", help="output folder (required unless --list-methods)")
    ev.add_argument("--quiet", action="store_true", help="no progress bars")
    ev.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="[NAME=]DIR",
        help="policy folder of a learned method (repeatable); a bare DIR is for 'ours'",
    )
    _add_scenario_flags(ev)
    ev.set_defaults(func=cmd_evaluate)

    for ep in entry_points(group=COMMAND_GROUP):
        ep.load()(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from drake_mm.viz import MeshcatPortError

    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("drake-mm: interrupted", file=sys.stderr)
        return 130
    except (CliError, ScenarioError, MeshcatPortError, ValueError, OSError, DrakeMmError) as e:
        msg = " ".join(str(e).split())
        print(msg if msg.startswith("drake-mm") else f"drake-mm: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""``drake-mm`` subcommands of the planning side: ``irm`` and ``show-plan`` (registered with
the foundation's CLI through the ``drake_mm.commands`` entry point)."""

import argparse

import numpy as np

from drake_mm.cli import CliError, _add_scenario_flags, _finish_meshcat, _scenario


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


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Adds ``irm`` and ``show-plan`` to the ``drake-mm`` subcommands."""
    irm = sub.add_parser("irm", help="build (or load from the cache) the inverse reachability map")
    irm.add_argument("--rebuild", action="store_true", help="ignore the cache")
    _add_scenario_flags(irm)
    irm.set_defaults(func=cmd_irm)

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

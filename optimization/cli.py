"""``drake-mm`` subcommands of the planning side: ``irm`` and ``show-plan`` (registered with
the foundation's CLI through the ``drake_mm.commands`` entry point)."""

import argparse
import signal
import sys
from typing import Any

import numpy as np

from drake_mm.cli import (
    NOISE_HELP,
    CliError,
    _add_scenario_flags,
    _scenario,
    _scene_index,
    add_recording_flags,
    check_recording_outputs,
    finish_recording,
    noise_flag,
    open_meshcat,
    seed_int,
)


def cmd_irm(args) -> int:
    from optimization.irm import cache_path, load_or_build_irm

    scenario = _scenario(args)

    def stop(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        irm = load_or_build_irm(scenario, rebuild=args.rebuild)
        counts = irm.total_counts
        print(f"IRM {cache_path(scenario)}")
        print(f"  grid: {irm.grid}; {irm.cells_total} cells evaluated, {len(irm)} with |IK| > 0")
        print(
            f"  |IK| histogram (1..): {np.bincount(counts)[1:].tolist()}; "
            f"per grasp: {dict(zip(irm.grasp_names, (irm.counts > 0).sum(axis=0).tolist()))}"
        )
        print(f"  build time {irm.build_seconds:.1f} s")
    except KeyboardInterrupt:
        print(
            f"drake-mm irm: interrupted; nothing half-written is left in {cache_path(scenario)} "
            "(run the command again: it loads a finished map or builds it)",
            file=sys.stderr,
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


def cmd_show_plan(args) -> int:
    from drake_mm.evaluation import noise_scale
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.scenes import sample_scenes
    from drake_mm.viz.recording import Extras, record_episodes
    from optimization.planners import PLANNERS

    method = args.method.lower()
    if method not in PLANNERS:
        raise CliError(f"unknown method {args.method!r}; known: {', '.join(PLANNERS)}")
    check_recording_outputs(args)
    scenario = _scenario(args)
    mc = MethodContext(
        scenario=scenario, noise_scale=noise_scale(args.noise), replan=not args.no_replan
    )
    spec = get_method(method)
    if spec.check is not None:
        spec.check(mc)
    runner: Any = spec.build(mc)  # a registry method with trace() (and irm_slice())
    scene = sample_scenes(scenario.sampler, args.scene + 1, args.seed)[args.scene]
    trace = runner.trace(scene, args.seed)
    replans = max(len(trace.plans) - 1, 0)
    print(
        f"{method.upper()} on scene {args.scene} of seed {args.seed}: {trace.outcome()}, "
        f"navigation {trace.nav_time:.1f} s, manipulation {trace.manip_time:.1f} s, "
        f"{replans} re-plan(s)"
    )
    for k, g in enumerate(trace.plans):
        print(f"  plan {k + 1}: base goal {np.round(g, 3).tolist()}")
    estimate = trace.first_estimate if trace.first_estimate is not None else scene.object_pose
    irm = runner.irm_slice(estimate)
    meshcat = open_meshcat(args)
    title = f"drake-mm show-plan: {method.upper()} on scene {args.scene} of seed {args.seed}"
    _, page = record_episodes(
        scenario, [trace], meshcat, title=title, extras=Extras(irm=irm), speed=args.speed
    )
    finish_recording(meshcat, args, page, [trace], runner.planning.ctx.station, irm=irm)
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Adds ``irm`` and ``show-plan`` to the ``drake-mm`` subcommands."""
    irm = sub.add_parser("irm", help="build (or load from the cache) the inverse reachability map")
    irm.add_argument("--rebuild", action="store_true", help="ignore the cache")
    _add_scenario_flags(irm)
    irm.set_defaults(func=cmd_irm)

    sp = sub.add_parser("show-plan", help="animate one planning episode in Meshcat")
    sp.add_argument("--method", required=True)
    sp.add_argument("--seed", type=seed_int, default=0)
    sp.add_argument(
        "--scene", type=_scene_index, default=0, help="index of the scene in the seed's list"
    )
    sp.add_argument("--noise", type=noise_flag, default="paper", help=NOISE_HELP)
    sp.add_argument("--no-replan", action="store_true")
    add_recording_flags(sp)
    _add_scenario_flags(sp)
    sp.set_defaults(func=cmd_show_plan)

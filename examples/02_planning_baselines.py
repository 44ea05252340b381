"""Solve each planning baseline (PBP, MDI, MNI, MNMM) on one scene and print the plans.

Run: ``.venv/bin/python examples/02_planning_baselines.py`` (the first run builds the IRM,
about 40 s on 2 cores, then it is read from the cache).
"""

import numpy as np

from drake_mm.config import load_scenario
from drake_mm.scenes import sample_scenes
from drake_mm.se2 import compose
from drake_mm.station import make_station
from drake_mm.stepped import SteppedScene
from optimization.irm import load_or_build_irm
from optimization.planners import PLANNERS, PlanningContext, make_planner


def main() -> None:
    scenario = load_scenario()
    station = make_station(scenario)
    irm = load_or_build_irm(scenario)
    ctx = PlanningContext.create(station, irm)
    scene = sample_scenes(scenario.sampler, 1, seed=0)[0]
    # What the robot sees from its start pose: a noisy object pose in its base frame.
    obs = SteppedScene(station).reset(scene)
    estimate = compose(np.asarray(scene.base_pose), obs)
    print(
        f"start {np.round(scene.base_pose, 3).tolist()}, true object "
        f"{np.round(scene.object_pose, 3).tolist()}, estimate {np.round(estimate, 3).tolist()}"
    )
    for name in PLANNERS:
        plan = make_planner(name, ctx).plan(np.asarray(scene.base_pose), estimate)
        if plan is None:
            print(f"{name.upper():5s} no valid base pose")
            continue
        arm = "tucked" if plan.q_pregrasp is None else np.round(plan.q_pregrasp, 2).tolist()
        print(
            f"{name.upper():5s} base goal {np.round(plan.base_goal, 3).tolist()}, "
            f"path {plan.path.time:5.1f} s, |IK| {plan.expected_ik:2d}, arm {arm}, "
            f"planned in {1e3 * plan.compute_s:.0f} ms"
        )


if __name__ == "__main__":
    main()

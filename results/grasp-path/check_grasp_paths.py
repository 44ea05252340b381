"""How many of the stepped scene's successful grasps have a grasp motion that collides.

    .venv/bin/python results/grasp-path/check_grasp_paths.py [--methods ours,ours-nocheck,mnmm,pbp]
        [--scenes 200] [--seed 777] [--points 41] [--out results/grasp-path/summary.json]

The stepped scene (every Table I number) times the grasp motion as the synchronised straight
joint-space motion from the arm at the grasp decision to the fastest IK solution for the true
object, and never checks it for collisions (issue 20's finding in the simulator). This runs
each method's episodes exactly as ``drake-mm evaluate`` does (the registered method, shipped
policies), and for every successful one checks that straight path at ``--points`` evenly
spaced configurations (ends excluded: the grasp configuration itself is in the IK set, i.e.
collision free) against the station's SceneGraph with the object at its true pose: arm-object,
arm-table, arm-base and arm-self, as ``IkSetSolver.in_collision``; and again with the object
moved far away (what collides then is the arm with the table, the base or itself). Printed and
written: per method the successes, those whose grasp path collides, and those of them whose
path collides without the object too.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from drake_mm.config import load_scenario
from drake_mm.methods import MethodContext, get_method
from drake_mm.scenes import sample_scenes
from drake_mm.timing import grasp_time

FAR = (100.0, 100.0, 0.0)


def grasp_path_collides(station, solver, base, obj, q_from, sols, points: int) -> bool:
    arm = station.scenario.arm
    target = grasp_time(
        q_from, sols, arm.velocity_limits(), arm.acceleration_limits(), station.arm_lower,
        station.arm_upper,
    ).target  # fmt: skip
    for s in np.linspace(0.0, 1.0, points + 2)[1:-1]:
        if solver.in_collision(base, obj, q_from + s * (target - q_from)):
            return True
    return False


def final_states(method, scene):
    """(success, base pose, arm at the grasp decision) of one episode of a built method."""
    if hasattr(method, "executor"):  # a planner: the executor's episode keeps its arm path
        ep = method.executor.run(method.planner, scene, method.name)
        return ep.success, ep.final_base_pose, ep.arm_path[-1]
    from rl.policy import run_policy_episode

    row = run_policy_episode(method.env, method.policy, scene, method.name)
    sim = method.env.unwrapped.scene
    return bool(row["success"]), sim.base_pose.copy(), sim.q_arm.copy()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", default="ours,ours-nocheck,mnmm,pbp")
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--points", type=int, default=41)
    ap.add_argument("--out", default=str(Path(__file__).with_name("summary.json")))
    args = ap.parse_args()
    sc = load_scenario()
    scenes = sample_scenes(sc.sampler, args.scenes, args.seed)
    mc = MethodContext(scenario=sc)
    result = {}
    for name in args.methods.split(","):
        method = get_method(name).build(mc)
        env = getattr(method, "env", None)
        station = env.unwrapped.station if env is not None else method.planning.ctx.station
        from drake_mm.ik_set import IkSetSolver

        solver = IkSetSolver(station)
        ok = collide = without = 0
        for scene in scenes:
            success, base, q = final_states(method, scene)
            if not success:
                continue
            ok += 1
            sols = solver.compute(base, scene.object_pose, reasons=False).all_solutions()
            n = args.points
            hit = grasp_path_collides(station, solver, base, scene.object_pose, q, sols, n)
            collide += hit
            without += hit and grasp_path_collides(station, solver, base, FAR, q, sols, n)
        result[name] = {"successes": ok, "grasp_path_collides": collide,
                        "share": round(collide / max(ok, 1), 4),
                        "collides_without_the_object": without}  # fmt: skip
        print(name, result[name], flush=True)
    record = {"command": "python results/grasp-path/check_grasp_paths.py", "args": vars(args),
              "methods": result}  # fmt: skip
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Which execution rule was acting when `ours` (the policy under every rule) collided.

    .venv/bin/python results/learning/levers/rule_collisions.py POLICY_DIR [--seed 777]
        [--scenes 500] [--out FILE.json]

Scenes of ``--seed`` (default 777, the levers' measuring seed). The composite policy runs under
the rules ``ours`` executes it with (:func:`rl.execution.policy_rules`: for a policy trained
under rules, those of training plus the ones left out of it; until 2026-12-25 this script ran
the scenario's full rule set, grasp-firing rules included, whatever the policy); for each
episode that ends in a collision the script records the categories and what the rules did on the colliding step
(:class:`drake_mm.execution.Decision`: the servo fraction, the base lookahead, the guard) and,
for an arm collision with the object, the arm's distance to the object at the *estimate* at
the end of that step: the rules check the path against the estimate and its shifts, so a
collision the servo caused with the true object is one the estimate did not show; and the
rules' history over the episode (per step ``v`` a vetoed grasp, ``l`` the lookahead's base
command, ``s`` the servo, ``-`` none). Summary: collisions by category, and of them how many
came on a servo step.
"""

import collections
import json
from pathlib import Path

import numpy as np
import scene_args  # this folder's command line

from rl.envs import PreGraspEnv
from rl.execution import policy_rules, supervised
from rl.policy import LayeredPolicy
from rl.registration import make_env


def arm_distance(env: PreGraspEnv, object_pose) -> float:
    """Smallest distance over every unfiltered pair (m, capped at 0.2), the object at
    ``object_pose`` in W and the robot where it is."""
    solver = env.solver
    solver._set_scene(env.scene.base_pose, object_pose)
    solver.checker.set_arm(np.asarray(env.scene.q_arm, float))
    return float(solver.checker.minimum_distance(0.2))


def main() -> int:
    ap = scene_args.parser(__doc__, seed=777, scenes=500)
    args = ap.parse_args()
    sc, scenes = scene_args.scenario_and_scenes(args)
    folder = Path(args.policy)
    policy = LayeredPolicy(folder)
    env = supervised(make_env(sc), policy_rules(folder, sc))
    base: PreGraspEnv = env.env  # type: ignore[assignment]
    rows = []
    for i, scene in enumerate(scenes):
        obs, _ = env.reset(options={"scene": scene})
        history = []  # per step: what the rules did (v: grasp vetoed, l: lookahead, s: servo)
        while True:
            obs, _, term, trunc, info = env.step(policy.act(obs))
            history.append(
                "v" * info["grasp_vetoed"]
                + "l" * info["base_lookahead"]
                + "s" * (info["arm_servo"] > 0)
                or "-"
            )
            if term or trunc:
                break
        if info["collided"]:
            row = {
                "scene": i,
                "step": env.scene.steps,
                "categories": list(info["categories"]),
                "arm_servo": info["arm_servo"],
                "base_lookahead": bool(info["base_lookahead"]),
                "arm_guard": info["arm_guard"],
                "history": " ".join(history),
            }
            if "arm-object" in info["categories"]:
                row["distance_at_estimate"] = arm_distance(base, base.object_estimate_world())
            rows.append(row)
    by_category = collections.Counter(c for r in rows for c in r["categories"])
    servo = collections.Counter(c for r in rows if r["arm_servo"] > 0 for c in r["categories"])
    record = {
        "policy": args.policy,
        "seed": args.seed,
        "scenes": len(scenes),
        "collisions": len(rows),
        "by_category": dict(by_category),
        "on_a_servo_step_by_category": dict(servo),
        "rows": rows,
    }
    text = json.dumps(record, indent=2)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(json.dumps({k: v for k, v in record.items() if k != "rows"}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

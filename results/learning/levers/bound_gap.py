"""Where `ours` loses its time against the per-scene bound: navigation steps and grasp time.

    .venv/bin/python results/learning/levers/bound_gap.py POLICY_DIR [--seed 777] [--scenes 100]
        [--out FILE.json] [--speed-boost X]

`ours` as `drake-mm evaluate` runs it (the policy under the rules it is deployed with,
:func:`rl.execution.policy_rules`), on scenes of ``--seed`` (default 777, a lever seed). For
each successful episode, in whole control steps from the start:

* ``bound``: the bound's navigation steps (``optimization.bound``: the least whole-step drive to
  any base pose with IK for the true object);
* ``first_true_ik``: the first step at which the base stands where the true object's IK set is
  non-empty (what the bound counts);
* ``first_robust``: the first step at which the grasp check passes (the estimate and its
  +-k sigma shifts: what a robust grasp needs);
* ``grasp``: the step of the grasp.

And at the grasp: the grasp time left, the same for the fastest IK solution of the *estimate*
(what the robot could have aimed at), the largest joint gap left, and the arm servo's fraction
on the step before (``execution.servo_fractions``; 0 on a vetoed step, null without a servo).
Printed and written to ``--out``: the histograms of the step differences and the means.

``--speed-boost X`` (a diagnostic, not a method): pi_base's normalised speed action is raised
by X (at most to 1) wherever it exceeds 0.5, the layers above seeing the raised action; the
record then also has the success rate and the mean times of every scene.
"""

import collections
from pathlib import Path

import numpy as np
import scene_args  # this folder's command line

from drake_mm.timing import grasp_time
from optimization.methods import build_bound
from rl.execution import policy_rules, supervised
from rl.policy import LayeredPolicy
from rl.registration import make_env


def episode(env, policy, scene) -> dict | None:
    obs, _ = env.reset(options={"scene": scene})
    first_true = first_robust = None
    servo = None
    k = 0
    while True:
        if first_true is None and len(env.ik_solutions(env.scene.base_pose, env.scene.object_pose)):
            first_true = k
        if first_robust is None and env.supervisor.grasp_is_robust():
            first_robust = k
        obs, _, term, trunc, info = env.step(policy.act(obs))
        if term or trunc:
            break
        servo = info.get("arm_servo")
        k += 1
    if not info["success"]:
        return None
    st, q = env.station, env.scene.q_arm

    def fastest(object_pose):
        sols = env.ik_solutions(env.scene.base_pose, object_pose)
        return grasp_time(q, sols, env.v_arm, env.a_arm, st.arm_lower, st.arm_upper)

    true = fastest(env.scene.object_pose)
    return {
        "first_true_ik": first_true,
        "first_robust": first_robust,
        "grasp": k,
        "manip_time": info["manip_time"],
        "manip_time_for_estimate": fastest(env.object_estimate_world()).time,
        "largest_joint_gap": float(np.abs(true.target - q).max()),
        "servo_fraction": servo,
    }


def main() -> int:
    ap = scene_args.parser(__doc__, seed=777, scenes=100)
    ap.add_argument("--speed-boost", type=float, default=0.0)
    args = ap.parse_args()
    sc, scenes = scene_args.scenario_and_scenes(args)
    folder = Path(args.policy)
    env = supervised(make_env(sc), policy_rules(folder, sc))
    policy, bound = LayeredPolicy(folder), build_bound(sc)
    if args.speed_boost:
        pi_base = policy.pi_base

        def boosted(s_obj):
            a = np.array(pi_base(s_obj), dtype=float)
            if a[0] > 0.5:
                a[0] = min(1.0, a[0] + args.speed_boost)
            return a

        policy.pi_base = boosted
    rows, totals = [], []
    for scene in scenes:
        row = episode(env, policy, scene)
        totals.append(None if row is None else env.scene.time + row["manip_time"])
        if row is not None:
            row["bound"] = round(bound(scene)["bound_nav_time"] / sc.control.dt)
            rows.append(row)

    def hist(a: str, b: str) -> dict:
        c = collections.Counter(r[a] - r[b] for r in rows if r[a] is not None and r[b] is not None)
        return {str(k): v for k, v in sorted(c.items())}

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    servo = collections.Counter(str(r["servo_fraction"]) for r in rows)
    record = {
        "policy": str(folder),
        "seed": args.seed,
        "scenes": args.scenes,
        "speed_boost": args.speed_boost,
        "successful": len(rows),
        "total_time": float(np.mean([t for t in totals if t is not None])),
        "steps": {k: mean(k) for k in ("bound", "first_true_ik", "first_robust", "grasp")},
        "first_true_ik_minus_bound": hist("first_true_ik", "bound"),
        "first_robust_minus_first_true_ik": hist("first_robust", "first_true_ik"),
        "grasp_minus_first_robust": hist("grasp", "first_robust"),
        "manip_time": mean("manip_time"),
        "manip_time_for_estimate": mean("manip_time_for_estimate"),
        "largest_joint_gap": mean("largest_joint_gap"),
        "servo_fraction_before_grasp": dict(sorted(servo.items())),
    }
    return scene_args.write_record(record, args.out)


if __name__ == "__main__":
    raise SystemExit(main())

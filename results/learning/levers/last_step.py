"""What `ours` does on its last steps: the servo's choice, and pi_grasp's grasp against the
first robust pose.

    .venv/bin/python results/learning/levers/last_step.py POLICY_DIR [--seed 777] [--scenes 200]
        [--out FILE.json]

`ours` as `drake-mm evaluate` runs it (the policy under :func:`rl.execution.policy_rules`), on
scenes of ``--seed`` (default 777, a lever seed). Two records, printed and written to
``--out``:

* ``servo``: every step on which ``final_servo`` is predicted to apply (the check passes at the
  pose the step's base command reaches): the largest joint gap from the arm to the fastest IK
  solution for the estimate there before the step, and after the full one-step servo toward
  it; whether that full step's path passes the servo's check
  (:meth:`~drake_mm.execution.Supervisor.servo_path_free`); and what the servo took (its
  fraction, and the standoff in m: 0 for a fraction of the step toward the grasp
  configuration; ``none``: the policy's own arm command).
* ``grasp``: per successful episode, the control steps between the first base pose where the
  grasp check passes (for the estimate of that step) and the grasp; pi_grasp's score
  (a + 1) / 2 at that first pose; and the total time as run against the total time had the
  robot grasped there (the grasp time from the arm there to the true object's IK set at that
  pose) — grouped by the number of steps late.
"""

import collections
from pathlib import Path

import numpy as np
import scene_args  # this folder's command line

from drake_mm.timing import grasp_time
from rl.execution import policy_rules, supervised
from rl.policy import LayeredPolicy
from rl.registration import make_env


def main() -> int:
    ap = scene_args.parser(__doc__, seed=777, scenes=200)
    args = ap.parse_args()
    sc, scenes = scene_args.scenario_and_scenes(args)
    folder = Path(args.policy)
    env = supervised(make_env(sc), policy_rules(folder, sc))
    policy, sup, st = LayeredPolicy(folder), env.supervisor, env.station
    servo_rows: list[dict] = []
    servo_command = sup.servo_command

    def traced(v: float, omega: float):
        """The supervisor's servo, with what it chose from recorded."""
        sim = env.scene
        pred = sim.rest_pose_after(v, omega)
        predicted = sup.grasp_is_robust(base_pose=pred)
        servo = servo_command(v, omega)
        if predicted:
            sols = sup.ik_solutions(pred, sup.estimate_and_shifts()[0])
            fast = grasp_time(sim.q_arm, sols, sup.v_arm, sup.a_arm, st.arm_lower, st.arm_upper)
            full = sup.servo_velocity(sols)
            servo_rows.append(
                {
                    "gap_before": float(np.abs(fast.target - sim.q_arm).max()),
                    "gap_after_full": float(np.abs(fast.target - sim.q_arm - full * sim.dt).max()),
                    "full_free": sup.servo_path_free(v, omega, full),
                    "took": "none" if servo is None else f"{servo.fraction:g}/{servo.standoff:g}",
                }
            )
        return servo

    sup.servo_command = traced
    late: dict[int, list[dict]] = collections.defaultdict(list)
    for scene in scenes:
        obs, _ = env.reset(options={"scene": scene})
        first = None
        k = 0
        while True:
            if first is None and sup.grasp_is_robust():
                sols = env.ik_solutions(env.scene.rest_pose(), env.scene.object_pose)
                here = grasp_time(
                    env.scene.q_arm, sols, env.v_arm, env.a_arm, st.arm_lower, st.arm_upper
                ).time
                score = (float(policy.act(obs)[-1]) + 1.0) / 2.0
                first = (k, env.scene.time + here, score)
            obs, _, term, trunc, info = env.step(policy.act(obs))
            if term or trunc:
                break
            k += 1
        if info["success"] and first is not None:
            real = env.scene.time + info["manip_time"]
            late[k - first[0]].append({"at_first": first[1], "as_run": real, "score": first[2]})

    def mean(rows, key):
        return float(np.mean([r[key] for r in rows]))

    record = {
        "policy": str(folder),
        "seed": args.seed,
        "scenes": args.scenes,
        "servo": {
            "steps": len(servo_rows),
            "gap_before": mean(servo_rows, "gap_before"),
            "gap_after_full": mean(servo_rows, "gap_after_full"),
            "full_free": sum(r["full_free"] for r in servo_rows),
            "took (fraction/standoff m)": dict(
                sorted(collections.Counter(r["took"] for r in servo_rows).items())
            ),
        },
        "grasp": {
            str(steps): {
                "episodes": len(rows),
                "total_as_run": mean(rows, "as_run"),
                "total_grasping_at_first": mean(rows, "at_first"),
                "score_at_first": [min(r["score"] for r in rows), max(r["score"] for r in rows)],
            }
            for steps, rows in sorted(late.items())
        },
    }
    return scene_args.write_record(record, args.out)


if __name__ == "__main__":
    raise SystemExit(main())

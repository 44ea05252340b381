"""Where a layered policy executed without rules (``ours-nocheck``) spends its time.

    .venv/bin/python results/learning/levers/diagnose.py POLICY_DIR [--seed 4242] [--scenes 150]
        [--out FILE.json]

Scenes of ``--seed`` (default 4242: neither a training, validation nor evaluation seed). Per
policy, three measurements, each printed and written to ``--out``:

* ``base``: pi_base alone in layer 1's reach environment (``BaseLayerEnv(reach_sigmas=k)``):
  the share (and count) of scenes where it reaches a base pose robust by k sigmas
  (``execution.sigmas``) for the true object, the mean time until it does, the count of
  scenes where it collides first, and its mean speed v / v_max over every step.
* ``composite``: the three layers, every decision carried out: success, navigation and
  manipulation time of successful episodes, the mean time of the first base pose where the
  true IK set is non-empty, the control steps pi_grasp drives on after it, and pi_base's
  normalised speed (v / v_max) on the last steps before the grasp.
* ``arm``: at pi_grasp's grasp decision, the grasp time pi_arm leaves, against the grasp time
  had the arm stood at the fastest IK solution of BP-Net's target (the IK set at BP-Net's
  predicted grasp base pose for the estimate) of the step before: what the shaped reward (7)
  asks of pi_arm.
"""

from pathlib import Path

import numpy as np
import scene_args  # this folder's command line

from drake_mm.timing import grasp_time
from rl.bpnet import BpNet
from rl.layers import frozen
from rl.policy import LayeredPolicy
from rl.policy_io import load_layer_policy
from rl.registration import make_env, make_layer_env


def base_reach(folder: Path, scenes, sc, hold: int = 0) -> dict:
    """pi_base alone in layer 1's reach environment; with ``hold`` K > 0 the episode goes on
    K steps past the reach (``BaseLayerEnv``'s hold), and a collision in them is counted
    apart, with the step past the reach it came at (1 to K)."""
    pi = frozen(load_layer_policy(folder / "layer1"))
    env = make_layer_env(
        1, scenario=sc, execution="none", reach_sigmas=sc.execution.sigmas, reach_hold=hold
    )
    times, collided, speeds, after = [], 0, [], []
    for scene in scenes:
        obs, _ = env.reset(options={"scene": scene})
        past = None  # steps since the reach
        while True:
            action = pi(obs)
            speeds.append((float(np.clip(action[0], -1, 1)) + 1.0) / 2.0)  # v / v_max
            obs, _, term, trunc, info = env.step(action)
            if info.get("reached"):
                times.append(info["nav_time"])
                past = 0
            elif past is not None:
                past += 1
            if term or trunc:
                break
        if info["collided"] and past is not None:
            after.append(past)
        elif info["collided"]:
            collided += 1
    out = {
        "reached": len(times) / len(scenes),
        "time_to_robust_pose": float(np.mean(times)) if times else None,
        "reached_scenes": len(times),
        "collided_scenes": collided,
        "mean_speed": float(np.mean(speeds)),  # v / v_max over every step
    }
    if hold:
        out["hold"] = hold
        out["collided_after_reach"] = len(after)
        out["collided_at_step_past_reach"] = {k: after.count(k) for k in sorted(set(after))}
    return out


def composite_and_arm(folder: Path, scenes, sc) -> tuple[dict, dict]:
    env, policy, bpnet = make_env(sc), LayeredPolicy(folder), BpNet.load(folder / "bpnet")
    st = env.station

    def fastest(q, sols):
        return grasp_time(q, sols, env.v_arm, env.a_arm, st.arm_lower, st.arm_upper)

    rows = []
    for scene in scenes:
        obs, _ = env.reset(options={"scene": scene})
        first, speeds, q_target = None, [], None
        while True:
            if first is None and env.ik_count() > 0:
                first = (env.scene.steps, env.scene.time)
            action = policy.act(obs)
            command = env.decode(action)
            if not command.grasp:
                speeds.append(command.v / sc.base.v_max)
                base = bpnet.grasp_base_pose(env.scene.base_pose, obs[:4])
                sols = env.ik_solutions(base, env.object_estimate_world())
                q_target = fastest(env.scene.q_arm, sols).target if len(sols) else None
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        row = {"success": bool(info["success"]), "nav": env.scene.time, "first": first}
        if info["success"]:
            row["manip"] = info["manip_time"]
            true_sols = env.ik_solutions(env.scene.base_pose, env.scene.object_pose)
            if q_target is not None:
                row["manip_at_target"] = fastest(q_target, true_sols).time
        row["speeds"] = speeds
        rows.append(row)
    ok = [r for r in rows if r["success"]]
    reached = [r for r in ok if r["first"] is not None]
    last = {}  # pi_base's speed k driving steps before the grasp decision
    for k in (4, 3, 2, 1):
        speeds = [r["speeds"][-k] for r in ok if len(r["speeds"]) >= k]
        last[f"speed_step_minus_{k}"] = float(np.mean(speeds))
    composite = {
        "success": len(ok) / len(rows),
        "nav_time": float(np.mean([r["nav"] for r in ok])),
        "manip_time": float(np.mean([r["manip"] for r in ok])),
        "first_nonempty_time": float(np.mean([r["first"][1] for r in reached])),
        "steps_driven_on_after_first_nonempty": float(
            np.mean([len(r["speeds"]) - r["first"][0] for r in reached])
        ),
        **last,
    }
    with_target = [r for r in ok if "manip_at_target" in r]
    arm = {
        "manip_time": float(np.mean([r["manip"] for r in with_target])),
        "manip_time_at_bpnet_target": float(np.mean([r["manip_at_target"] for r in with_target])),
        "episodes": len(with_target),
    }
    return composite, arm


def main() -> int:
    ap = scene_args.parser(__doc__, seed=4242, scenes=150)
    args = ap.parse_args()
    sc, scenes = scene_args.scenario_and_scenes(args)
    folder = Path(args.policy)
    composite, arm = composite_and_arm(folder, scenes, sc)
    record = {
        "policy": str(folder),
        "seed": args.seed,
        "scenes": args.scenes,
        "base": base_reach(folder, scenes, sc),
        "composite": composite,
        "arm": arm,
    }
    return scene_args.write_record(record, args.out)


if __name__ == "__main__":
    raise SystemExit(main())

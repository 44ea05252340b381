"""Where π_base's base–table collisions come from, for a layered policy without rules.

    .venv/bin/python results/learning/levers/collisions.py POLICY_DIR [--seed 777] [--scenes 500]
        [--out FILE.json] [--base-only] [--hold K]

Scenes of ``--seed`` (default 777, the levers' measuring seed; never a training, validation or
evaluation seed). Two measurements, printed and written to ``--out``:

* ``base``: π_base alone in layer 1's reach environment (``BaseLayerEnv(reach_sigmas=k)``,
  k = ``execution.sigmas``): how many scenes reach a base pose robust by k sigmas for the true
  object, how many collide first, and the mean time to the robust pose; with ``--hold K`` the
  episode goes on K steps past that pose (``train --layer1-hold``'s environment) and the
  collisions there are counted too (what happens where the composite's pi_grasp waits).
* ``composite``: the three layers, every decision carried out (``ours-nocheck``): each failed
  episode with its categories, its step count, and the first step at which the base stood at a
  robust pose (``null``: never) — a collision one step after it is π_grasp driving on from
  where the grasp would have succeeded; one with ``null`` is π_base driving into the table on
  its own approach.
"""

from pathlib import Path

import scene_args  # this folder's command line
from diagnose import base_reach  # this folder's script: pi_base alone in layer 1's env

from rl.policy import LayeredPolicy
from rl.registration import make_env


def base_alone(folder: Path, scenes, sc, hold: int = 0) -> dict:
    r = base_reach(folder, scenes, sc, hold)
    held = ("hold", "collided_after_reach", "collided_at_step_past_reach")
    return {
        "scenes": len(scenes),
        "reached": r["reached_scenes"],
        "collided": r["collided_scenes"],
        "time_to_robust_pose": r["time_to_robust_pose"],
        "mean_speed": r["mean_speed"],
        **{k: r[k] for k in held if k in r},
    }


def composite_failures(folder: Path, scenes, sc) -> dict:
    env, policy = make_env(sc), LayeredPolicy(folder)
    rows = []
    for i, scene in enumerate(scenes):
        obs, _ = env.reset(options={"scene": scene})
        first_robust = None
        while True:
            if first_robust is None and env.robust_here(sc.execution.sigmas):
                first_robust = env.scene.steps
            obs, _, term, trunc, info = env.step(policy.act(obs))
            if term or trunc:
                break
        if not info["success"]:
            rows.append(
                {
                    "scene": i,
                    "steps": env.scene.steps,
                    "first_robust_step": first_robust,
                    "categories": info.get("categories"),
                    "grasp": bool(info.get("grasp")),
                }
            )
    base_table = [r for r in rows if "base-table" in (r["categories"] or [])]
    return {
        "scenes": len(scenes),
        "failures": len(rows),
        "base_table": len(base_table),
        "base_table_after_a_robust_pose": sum(
            r["first_robust_step"] is not None for r in base_table
        ),
        "rows": rows,
    }


def main() -> int:
    ap = scene_args.parser(__doc__, seed=777, scenes=500)
    ap.add_argument("--base-only", action="store_true", help="only π_base (a folder with layer1)")
    ap.add_argument("--hold", type=int, default=0, help="π_base goes on K steps past the reach")
    args = ap.parse_args()
    sc, scenes = scene_args.scenario_and_scenes(args)
    folder = Path(args.policy)
    record = {
        "policy": str(folder),
        "seed": args.seed,
        "base": base_alone(folder, scenes, sc, args.hold),
    }
    if not args.base_only:
        record["composite"] = composite_failures(folder, scenes, sc)
    return scene_args.write_record(record, args.out)


if __name__ == "__main__":
    raise SystemExit(main())

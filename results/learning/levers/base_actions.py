"""What pi_base commands in the composite, as `ours` executes it: its normalised actions.

    .venv/bin/python results/learning/levers/base_actions.py POLICY_DIR [--seed 777]
        [--scenes 40] [--out FILE.json]

Scenes of ``--seed`` (default 777, a lever seed), the composite policy under the rules ``ours``
runs it with (:func:`rl.execution.policy_rules`). At every step it records pi_base's own action
(a_v, a_omega), before the clip to [-1, 1] that the layers above and the environment apply (a
layer 1 trained with ``--layer1-headroom`` may command past it). Printed and written: the
quantiles of a_v and |a_omega|, the share of steps at or past the limits, and the mean speed
the environment drives, (clip(a_v) + 1) / 2 of v_max (the slow steps in front of the table
included).
"""

from pathlib import Path

import numpy as np
import scene_args  # this folder's command line

from rl.execution import policy_rules, supervised
from rl.layers import clip_base_action
from rl.policy import LayeredPolicy
from rl.registration import make_env

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def main() -> int:
    args = scene_args.parser(__doc__, seed=777, scenes=40).parse_args()
    sc, scenes = scene_args.scenario_and_scenes(args)
    folder = Path(args.policy)
    env = supervised(make_env(sc), policy_rules(folder, sc))
    policy = LayeredPolicy(folder)
    pi_base, actions = policy.pi_base, []

    def recorded(s_obj):
        a = np.array(pi_base(s_obj), dtype=float)
        actions.append(a)
        return a

    policy.pi_base = recorded
    for scene in scenes:
        obs, _ = env.reset(options={"scene": scene})
        while True:
            obs, _, term, trunc, _ = env.step(policy.act(obs))
            if term or trunc:
                break
    a = np.array(actions)
    clipped = clip_base_action(a)
    record = {
        "policy": str(folder),
        "seed": args.seed,
        "scenes": args.scenes,
        "steps": len(a),
        "quantiles": list(QUANTILES),
        "a_v": np.quantile(a[:, 0], QUANTILES).round(4).tolist(),
        "abs_a_omega": np.quantile(np.abs(a[:, 1]), QUANTILES).round(4).tolist(),
        "share_at_full_speed": float(np.mean(a[:, 0] >= 1.0)),
        "share_at_turn_limit": float(np.mean(np.abs(a[:, 1]) >= 1.0)),
        "mean_speed_of_v_max": float(np.mean((clipped[:, 0] + 1.0) / 2.0)),
    }
    return scene_args.write_record(record, args.out)


if __name__ == "__main__":
    raise SystemExit(main())

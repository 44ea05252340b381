"""A policy trained in the stepped environment, evaluated in ``drake_mm/PreGraspSim-v0`` (the
pydrake ``DrakeGymEnv`` over the simulation Diagram) and, on the same scenes, in the stepped
``PreGraspEnv`` it was trained in: success rate and mean times side by side. The shipped policy
acts without execution rules (``ours-nocheck``, the paper's execution): the gym environments
carry out the policy's own actions.

Run: ``.venv/bin/python examples/06_stepped_policy_in_drake_gym.py [EPISODES] [SEED]``
"""

import sys

import numpy as np

from drake_mm.config import load_scenario
from drake_mm.methods import MethodContext, get_method
from drake_mm.scenes import sample_scenes
from rl.envs import PreGraspEnv
from rl.methods import PolicyMethod
from rl.policy import DEFAULT_POLICY
from rl.sim_gym import PreGraspSimEnv


def rollout(env, policy, scene) -> dict:
    """One episode of ``policy`` on ``scene`` in ``env``: success and times (s)."""
    obs, _ = env.reset(options={"scene": scene})
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        if terminated or truncated:
            break
    if isinstance(env, PreGraspSimEnv):
        return {"success": info["success"], "nav": info["nav_time"], "manip": info["manip_time"]}
    manip = info["manip_time"] if info["success"] else None
    return {"success": bool(info["success"]), "nav": info["nav_time"], "manip": manip}


def summary(rows: list[dict]) -> str:
    ok = [r for r in rows if r["success"]]
    nav = np.mean([r["nav"] for r in ok]) if ok else float("nan")
    manip = np.mean([r["manip"] for r in ok]) if ok else float("nan")
    return f"success {100 * len(ok) / len(rows):5.1f} %, nav {nav:6.2f} s, manip {manip:5.2f} s"


def main(episodes: int = 10, seed: int = 0) -> dict[str, list[dict]]:
    scenario = load_scenario()
    mc = MethodContext(scenario=scenario, policy=str(DEFAULT_POLICY))
    method = get_method("ours-nocheck").build(mc)
    if not isinstance(method, PolicyMethod):
        raise TypeError("ours-nocheck is not a policy method")
    policy = method.policy  # trained in the stepped env
    scenes = sample_scenes(scenario.sampler, episodes, seed)
    out = {}
    for name, env in (("stepped", PreGraspEnv(scenario)), ("simulator", PreGraspSimEnv(scenario))):
        out[name] = [rollout(env, policy, s) for s in scenes]
        print(f"{name:9s} ({episodes} scenes, seed {seed}): {summary(out[name])}")
    return out


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))

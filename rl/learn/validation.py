"""Validation of a stage while it trains: the fixed scenes, the episode loop, the ranking of
checkpoints (``select_best``)."""

import numpy as np

from drake_mm.config import Scenario
from drake_mm.scenes import Scene, sample_scenes
from rl.learn.config import EVAL_SEED


def eval_scenes(scenario: Scenario, n: int) -> list[Scene]:
    """The fixed validation scenes of the learning curves (seed :data:`EVAL_SEED`)."""
    return sample_scenes(scenario.sampler, n, EVAL_SEED)


def evaluate_layer(layer_env, policy, scenes: list[Scene], layer: int) -> dict:
    """Success rate, mean return and mean grasp time of ``policy`` on fixed scenes
    (deterministic actions).

    Success: layer 1 reaches a base pose with |IK| > 0 without collision (nor one in the steps
    it goes on after the reach, with ``BaseLayerEnv``'s hold); layers 2 and 3 grasp
    with |IK| > 0 for the true object pose.
    """
    returns, successes, manip, total = [], [], [], []
    steps = 0
    for scene in scenes:
        obs, _ = layer_env.reset(options={"scene": scene})
        ret, reached = 0.0, False
        while True:
            obs, r, term, trunc, info = layer_env.step(policy(obs))
            steps += 1
            ret += r
            reached |= info["ik_count"] > 0 and not info["collided"]
            if term or trunc:
                break
        if layer == 1:  # with BaseLayerEnv's hold, a collision past the reach fails it
            ok = reached and not info.get("collided_after_reach", False)
        else:
            ok = bool(info["success"])
        successes.append(ok)
        returns.append(ret)
        if info["success"] and info["manip_time"] is not None:
            manip.append(info["manip_time"])
            total.append(info["manip_time"] + info["nav_time"])
    return {
        "success": float(np.mean(successes)),
        "return": float(np.mean(returns)),
        "manip_time": float(np.mean(manip)) if manip else None,
        "total_time": float(np.mean(total)) if total else None,
        "steps": steps,
    }


def selection_key(layer: int, row: dict) -> tuple[float, ...]:
    """Validation ranking of a checkpoint (larger is better): success first, then the return
    (layers 1, 2) or the negated mean grasp time (layer 3)."""
    if layer == 3:  # ties (e.g. no success at all) go to the larger return
        manip = row.get("manip_time")
        return (row["success"], -manip if manip is not None else -np.inf, row["return"])
    return (row["success"], row["return"])


__all__ = ["eval_scenes", "evaluate_layer", "selection_key"]

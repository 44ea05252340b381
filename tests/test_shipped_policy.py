"""The shipped layered policy (results/policy) on fresh scenes with the paper's noise."""

import numpy as np
import pytest

from drake_mm.config import Scenario
from drake_mm.scenes import sample_scenes
from rl.envs import PreGraspEnv
from rl.policy import DEFAULT_POLICY, LayeredPolicy, run_policy_episode
from rl.train import EVAL_SEED


@pytest.fixture(scope="module")
def policy():
    return LayeredPolicy(DEFAULT_POLICY)


def test_shipped_policy_reaches_90_percent_on_fresh_scenes(policy):
    scenario = Scenario()
    seed = EVAL_SEED + 777  # neither the training nor the learning-curve scenes
    scenes = sample_scenes(scenario.sampler, 150, seed)
    env = PreGraspEnv(scenario, noise_scale=1.0)
    rows = [run_policy_episode(env, policy, s) for s in scenes]
    success = np.mean([r["success"] for r in rows])
    assert success >= 0.9, [r["failure"] for r in rows if not r["success"]]
    # Successful episodes have the paper's time decomposition.
    ok = [r for r in rows if r["success"]]
    assert all(r["nav_time"] > 0 and r["manip_time"] >= 0 for r in ok)


def test_composite_policy_actions_are_in_range(policy):
    env = PreGraspEnv()
    obs, _ = env.reset(seed=0)
    a = policy.act(obs)
    assert a.shape == (6,) and np.all(np.abs(a) <= 1.0)

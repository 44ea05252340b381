"""``rl.layers.frozen``: the fast deterministic view of a policy equals SB3's own
``predict(obs, deterministic=True)`` for every kind of policy the project acts with."""

from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import SAC

from drake_mm.config import Scenario
from rl.envs import PreGraspEnv
from rl.hrl_cl import StageEnv
from rl.hybrid import HybridSAC
from rl.layers import BaseLayerEnv, frozen
from rl.policy_io import load_layer_policy

SHIPPED = Path(__file__).resolve().parents[1] / "results" / "policy"


def _sac():
    return SAC("MlpPolicy", BaseLayerEnv(PreGraspEnv(Scenario())), seed=1, device="cpu")


def _hybrid():
    env = StageEnv(PreGraspEnv(Scenario()), 3)
    kw = {"net_arch": [32, 32], "hybrid": True, "grasp_bias": -2.0}
    return HybridSAC("MlpPolicy", env, seed=2, device="cpu", policy_kwargs=kw)


def _shipped(layer: int):
    return load_layer_policy(SHIPPED / f"layer{layer}")


MODELS = {
    "sac": _sac,
    "hybrid-sac": _hybrid,
    "shipped-layer1": lambda: _shipped(1),
    "shipped-layer2": lambda: _shipped(2),
    "shipped-layer3": lambda: _shipped(3),
}


@pytest.mark.parametrize("kind", list(MODELS))
def test_frozen_equals_sb3_predict(kind):
    model = MODELS[kind]()
    policy = getattr(model, "policy", model)
    space = policy.observation_space
    rng = np.random.default_rng(0)
    obs = rng.uniform(space.low, space.high, (300, *space.shape)).astype(np.float32)
    pi = frozen(model)
    for i, o in enumerate(obs):
        if i == 150:  # a training step in between switches the policy back to training mode
            policy.set_training_mode(True)
        got = pi(o)
        expected, _ = model.predict(o, deterministic=True)
        assert got.dtype == np.float64 and got.shape == policy.action_space.shape
        np.testing.assert_array_equal(got, expected.astype(float))  # bit for bit

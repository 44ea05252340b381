"""Gymnasium registration of the pre-grasp environment and its three layer environments.

Call :func:`register_envs` explicitly; importing this module registers nothing.
"""

import gymnasium as gym

from drake_mm.config import Scenario
from rl.envs import ENV_ID, PreGraspEnv
from rl.layers import ArmLayerEnv, BaseLayerEnv, GraspLayerEnv

LAYER_ENV_IDS = {
    1: "drake_mm/PreGraspBase-v0",
    2: "drake_mm/PreGraspGrasp-v0",
    3: "drake_mm/PreGraspArm-v0",
}


def make_layer_env(
    layer: int,
    pi_base=None,
    pi_grasp=None,
    bpnet=None,
    scenario: Scenario | None = None,
    noise_scale: float = 1.0,
    arm_joints: int = 6,
):
    """A layer environment (see :mod:`rl.layers`); the gymnasium entry point of the layers."""
    env = PreGraspEnv(scenario, noise_scale, arm_joints=arm_joints)
    if layer == 1:
        return BaseLayerEnv(env)
    if pi_base is None or (layer == 3 and pi_grasp is None):
        raise ValueError(f"layer {layer} needs its frozen lower-layer policies")
    if layer == 2:
        return GraspLayerEnv(env, pi_base)
    return ArmLayerEnv(env, pi_base, pi_grasp, bpnet)


def register_envs() -> None:
    """Registers ``drake_mm/PreGrasp-v0`` and the three layer environments with gymnasium
    (idempotent; call it explicitly, importing this module registers nothing)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="rl.envs:PreGraspEnv", max_episode_steps=None)
    for layer, env_id in LAYER_ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id, entry_point="rl.registration:make_layer_env", kwargs={"layer": layer}
            )

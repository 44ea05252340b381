"""The gymnasium environments of drake-mm: one factory for the environments training uses
(:func:`make_layer_env`) and their registration (:func:`register_envs`).

* ``drake_mm/PreGrasp-v0``: the whole task, :class:`~rl.envs.PreGraspEnv` (``execution="ours"``:
  under the execution rules ``ours`` trains with, :func:`rl.execution.training_rules`);
* ``drake_mm/PreGraspBase-v0``, ``-Grasp-v0``, ``-Arm-v0``: the three layer environments of
  :mod:`rl.layers` exactly as ``drake-mm train`` builds them (:func:`registered_layer_env`: its
  defaults, ``TrainConfig()``'s lever set and training scenario, execution ``ours``, BP-Net's
  shaped reward when given), the frozen lower layers
  given as callables (``pi_base=``, ``pi_grasp=``, ``bpnet=``) or read from a trained policy
  folder (``policy="results/policy"``).

Call :func:`register_envs` explicitly; importing this module registers nothing::

    import gymnasium as gym
    from rl.policy import LayeredPolicy
    from rl.registration import register_envs

    register_envs()
    env = gym.make("drake_mm/PreGraspArm-v0", policy="results/policy")  # layer 3, as trained
"""

from pathlib import Path

import gymnasium as gym

from drake_mm.config import Scenario, load_scenario
from rl.envs import ENV_ID, PreGraspEnv
from rl.execution import SupervisedEnv, supervised, training_rules
from rl.layers import ArmLayerEnv, BaseLayerEnv, GraspLayerEnv, Policy, frozen

LAYER_ENV_IDS = {
    1: "drake_mm/PreGraspBase-v0",
    2: "drake_mm/PreGraspGrasp-v0",
    3: "drake_mm/PreGraspArm-v0",
}


def make_env(
    scenario: Scenario | None = None,
    noise_scale: float = 1.0,
    arm_joints: int = 6,
    execution: str = "none",
) -> PreGraspEnv | SupervisedEnv:
    """The whole task, under the rules of ``execution`` (``none``: the bare environment)."""
    scenario = scenario or load_scenario()
    env = PreGraspEnv(scenario, noise_scale, arm_joints=arm_joints)
    return supervised(env, training_rules(execution, scenario))


def make_layer_env(
    layer: int,
    pi_base: Policy | None = None,
    pi_grasp: Policy | None = None,
    bpnet=None,
    *,
    policy: str | Path | None = None,
    scenario: Scenario | None = None,
    noise_scale: float = 1.0,
    arm_joints: int = 6,
    execution: str = "ours",
    wait_penalty: bool = True,
    shaping: bool = True,
    reach_sigmas: float | None = None,
    wait_sigmas: float | None = None,
    grasp_success: bool = False,
    arm_pregrasp: bool = False,
    veto_penalty: float = 0.0,
    reach_shaping: float = 0.0,
    reach_hold: int = 0,
    base_headroom: float = 0.0,
    gamma: float = 0.95,
):
    """The environment layer ``layer`` trains in (see :mod:`rl.layers`): the one factory of
    ``drake-mm train`` and of the registered environments.

    Args:
        layer: 1, 2 or 3.
        pi_base, pi_grasp: The frozen lower layers as callables ``obs -> action``.
        bpnet: Layer 3's BP-Net (eq. (7)); None: no shaped reward.
        policy: A trained policy folder to take the lower layers (and BP-Net) from instead.
        scenario, noise_scale, arm_joints: The world (defaults: the packaged scenario).
        execution: ``ours`` (the rules training uses) or ``none``.
        wait_penalty: Layer 2 also pays the time penalty for driving on where it could grasp.
        shaping: Layer 3 with BP-Net's reward when a BP-Net is given or found in ``policy``.
        reach_sigmas: Layer 1 ends at the first robust base pose (:class:`BaseLayerEnv`);
            None: the paper's eq. (2).
        wait_sigmas: Layer 2's wait penalty from the first robust base pose on
            (:class:`GraspLayerEnv`); None: the environment's wait term.
        grasp_success: Layer 2's grasp term +-alpha4 for success / failure instead of
            alpha4 |IK| (:class:`GraspLayerEnv`).
        veto_penalty: Layer 2 pays -``veto_penalty`` alpha4 for a grasp decision the
            execution rules veto (:class:`GraspLayerEnv`; True: 1).
        arm_pregrasp: Layer 3's eqs. (6), (7) toward the pre-grasp configurations
            (:class:`ArmLayerEnv`'s ``pregrasp``).
        reach_shaping: Layer 1's shaping weight C toward the nearest base pose robust by the
            scenario's ``execution.sigmas`` (:mod:`rl.reach`; the IRM is built and cached on
            first use); 0: none.
        reach_hold: Layer 1 goes on this many steps after the first robust base pose
            (:class:`BaseLayerEnv`'s ``hold``; needs ``reach_sigmas``); 0: it ends there.
        base_headroom: Layer 1's action headroom (:class:`BaseLayerEnv`'s ``headroom``).
        gamma: The learner's discount, for that shaping.

    Raises:
        ValueError: a layer without its lower layers, or an unknown layer.
    """
    if layer not in (1, 2, 3):
        raise ValueError(f"layer must be 1, 2 or 3, got {layer!r}")
    if policy is not None:
        pi_base, pi_grasp, bpnet = _lower_layers(Path(policy), layer, bpnet)
    env = make_env(scenario, noise_scale, arm_joints, execution)
    if layer == 1:
        reach = None
        if reach_shaping:
            from rl.reach import ReachShaping, RobustTimeToGo

            sc = env.scenario
            to_go = RobustTimeToGo.for_scenario(sc, env.scene.noise, sc.execution.sigmas)
            rw = sc.rewards
            reach = ReachShaping(to_go, reach_shaping, gamma, rw.tau_time, sc.control.dt)
        return BaseLayerEnv(
            env, reach_sigmas=reach_sigmas, shaping=reach, hold=reach_hold, headroom=base_headroom
        )
    if pi_base is None or (layer == 3 and pi_grasp is None):
        raise ValueError(f"layer {layer} needs its frozen lower-layer policies (or policy=DIR)")
    if layer == 2:
        return GraspLayerEnv(
            env,
            pi_base,
            wait_penalty=wait_penalty,
            wait_sigmas=wait_sigmas,
            grasp_success=grasp_success,
            veto_penalty=veto_penalty,
        )
    assert pi_grasp is not None  # checked above, for layer 3
    return ArmLayerEnv(env, pi_base, pi_grasp, bpnet if shaping else None, arm_pregrasp)


def _lower_layers(folder: Path, layer: int, bpnet):
    """Layers 1-2 (frozen) and BP-Net of a trained policy folder, as far as ``layer`` needs."""
    from rl.policy_io import load_layer_policy

    pi_base = frozen(load_layer_policy(folder / "layer1")) if layer >= 2 else None
    pi_grasp = frozen(load_layer_policy(folder / "layer2")) if layer >= 3 else None
    if layer == 3 and bpnet is None and (folder / "bpnet").is_dir():
        from rl.bpnet import BpNet

        bpnet = BpNet.load(folder / "bpnet")
    return pi_base, pi_grasp, bpnet


def registered_layer_env(layer: int, *lower, scenario: Scenario | None = None, **overrides):
    """:func:`make_layer_env` with ``drake-mm train``'s defaults (``TrainConfig()``: the
    lever set, and the scenario's ``rewards.alpha2`` times ``alpha2_scale``), the entry point
    of the registered layer environments; ``lower`` and ``overrides``: its other arguments."""
    from rl.learn.config import TrainConfig

    cfg = TrainConfig()
    kwargs = cfg.layer_env_kwargs(cfg.training_scenario(scenario or load_scenario()))
    kwargs.update(overrides)
    return make_layer_env(layer, *lower, **kwargs)


def register_envs() -> None:
    """Registers ``drake_mm/PreGrasp-v0`` and the three layer environments with gymnasium
    (idempotent; call it explicitly, importing this module registers nothing)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="rl.registration:make_env", max_episode_steps=None)
    for layer, env_id in LAYER_ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="rl.registration:registered_layer_env",
                kwargs={"layer": layer},
            )

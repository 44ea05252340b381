"""The learned policies as controllers of the simulation (:mod:`drake_mm.sim`): the registered
policy method, built as for the stepped scene, decides every control step on the sensor's
estimate and the measured state (entry points in ``pyproject.toml``, group
``drake_mm.controllers``)."""

import dataclasses as dc
from typing import cast

import numpy as np

from drake_mm.execution import Command
from drake_mm.methods import MethodContext, get_method
from drake_mm.sim.controllers import ControllerSpec
from drake_mm.stepped import ramp_velocity
from rl.envs import PreGraspEnv, obs_from_pose
from rl.execution import SupervisedEnv
from rl.methods import PolicyMethod


@dc.dataclass
class PolicyMemory:
    """What changes in a policy's episode: steps decided, the base pose at the last decision,
    whether the grasp was fired by an execution rule."""

    steps: int = 0
    last_base: np.ndarray | None = None
    grasp_by_rule: bool = False
    #: The arm's joint velocities (rad/s, (6,)) at the end of the last step, predicted from the
    #: commands as the reference ramps them (what the rules' model scene starts a step from).
    arm_vel: np.ndarray = dc.field(default_factory=lambda: np.zeros(6))
    #: The base twist (v, omega) commanded last, clamped (the simulated base reaches it well
    #: within a control step; what the rules' model stops from).
    base_twist: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))


class PolicyDecider:
    """A :class:`~drake_mm.sim.systems.Decider` of a policy method: the observation of the
    stepped environment (s_obj of the estimate, the measured moved joints), the policy's
    action decoded as there, carried out under the method's execution rules (the supervisor
    reads the measured state through the environment's stepped scene, which it never
    steps; under ``control.arm_dynamics: accel_limited`` with the arm's velocity predicted
    from the commands). The horizon ends the episode as there.

    Args:
        method: The policy method (its policy, environment and rules).
    """

    def __init__(self, method: PolicyMethod):
        self.policy = method.policy
        wrapped = method.env
        self.supervisor = wrapped.supervisor if isinstance(wrapped, SupervisedEnv) else None
        # The PreGraspEnv: its decoding, spaces and horizon; its stepped scene as the model.
        self.env = cast(PreGraspEnv, wrapped.unwrapped)
        self.joints = list(self.env.arm_joints)

    def initial_memory(self) -> PolicyMemory:
        return PolicyMemory()

    def decide(self, memory: PolicyMemory, estimate_B, base_pose, q_arm):
        env = self.env
        if memory.steps >= env.horizon:
            return memory, None
        model = env.scene
        model.base_pose, model.q_arm = np.asarray(base_pose, float), np.asarray(q_arm, float)
        model.arm_velocity = memory.arm_vel.copy()  # used under accel_limited only
        model.base_twist = memory.base_twist.copy()  # used under base_dynamics accel_limited
        obs = np.r_[obs_from_pose(estimate_B), model.q_arm[self.joints]]
        obs = np.clip(obs, env.obs_low, env.obs_high).astype(np.float32)
        command: Command = env.decode(self.policy.act(obs))
        if self.supervisor is not None:
            if memory.last_base is None:
                self.supervisor.reset(estimate_B)
            else:
                self.supervisor.observe(estimate_B, moved=model.base_pose - memory.last_base)
            command, decision = self.supervisor.supervise(command)
            memory.grasp_by_rule = decision.grasp_by_rule
        memory.last_base = model.base_pose.copy()
        if not command.grasp:
            memory.steps += 1
            memory.arm_vel = ramp_velocity(
                memory.arm_vel, command.qdot, model.qdot_max, model.qddot_max, model.dt
            )
            limits = np.array([model.v_max, model.omega_max])
            memory.base_twist = np.clip([command.v, command.omega], -limits, limits)
        return memory, command

    def outcome(self, memory: PolicyMemory) -> dict:
        return {
            "failure": "no grasp within the horizon",
            "grasp_by": "rule" if memory.grasp_by_rule else "policy",
        }


def build_policy_decider(name: str, mc: MethodContext) -> PolicyDecider:
    """The decider of the registered policy method ``name``."""
    method = get_method(name).build(mc)
    if not isinstance(method, PolicyMethod):
        raise TypeError(f"method {name!r} is not a policy method")
    return PolicyDecider(method)


def _spec(name: str) -> ControllerSpec:
    return ControllerSpec(name, lambda mc: build_policy_decider(name, mc))


OURS = _spec("ours")
OURS_NOCHECK = _spec("ours-nocheck")
OURS_EAGER = _spec("ours-eager")
OURS_3J = _spec("ours-3j")
HRL = _spec("hrl")
CL = _spec("cl")

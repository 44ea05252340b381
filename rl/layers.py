"""Layer environments of the layered learning (paper Section IV-B, Fig. 2).

Each wraps one :class:`~rl.envs.PreGraspEnv` (bare, or under execution rules:
:class:`rl.execution.SupervisedEnv`), exposes that layer's own observation and action,
drives the frozen lower layers (composite policies, eqs. (3) and (5)) and rewards the layer's
own terms (scaled by ``rewards.scale``):

* Layer 1, ``BaseLayerEnv``: obs s_obj (4); action a_base (2); reward eq. (2).
* Layer 2, ``GraspLayerEnv``: obs (s_obj, a_base) (6); action a grasp score in [-1, 1], a grasp
  when (a + 1) / 2 > tau_grasp (hybrid head); reward eq. (4) plus the authors' no-grasp penalty.
* Layer 3, ``ArmLayerEnv``: obs (s_obj, s_arm, a_base, a_grasp) (7 + n); action a_arm (n, the
  env's ``arm_joints``); reward eq. (6) plus the BP-Net shaped reward eq. (7).

Frozen policies are callables ``obs -> action`` (deterministic); see :func:`frozen`. A loaded
policy is checked against the spaces of the environment it acts in (:func:`layer_spaces`,
:func:`check_policy_spaces`).
"""

import math
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rl.envs import PreGraspEnv, arm_joint_indices, pose_from_obs
from rl.errors import CheckpointError
from rl.execution import SupervisedEnv
from rl.reach import ReachShaping

Policy = Callable[[np.ndarray], np.ndarray]
#: What a layer acts in: the environment, bare or under execution rules.
ActingEnv = PreGraspEnv | SupervisedEnv


def frozen(model) -> Policy:
    """A deterministic, non-learning view of an SB3 model or bare policy (its parameters are
    not touched): the action ``model.predict(obs, deterministic=True)`` returns, computed
    without ``predict``'s per-call overhead (it re-sets the training mode of every submodule
    and converts the observation through SB3's generic preprocessing each call, 2/3 of a
    learned episode's time); ``tests/test_rl_layers.py`` checks the two are equal."""
    import torch
    from stable_baselines3.sac.policies import SACPolicy

    policy = getattr(model, "policy", model)  # an algorithm (SAC, HybridSAC) or its policy
    low, high = policy.action_space.low, policy.action_space.high
    n_obs = int(np.prod(policy.observation_space.shape))
    actor = policy.actor
    # A plain SAC actor's deterministic action is tanh of its mean (SB3's squashed Gaussian
    # mode): computed directly, without building the action distribution. Others (the hybrid
    # actor, gSDE) go through SB3's ``_predict``.
    direct = type(policy) is SACPolicy and policy.squash_output and not actor.use_sde

    def act(obs: np.ndarray) -> np.ndarray:
        if policy.training:  # once, or again after a training step switched it back
            policy.set_training_mode(False)
        x = torch.as_tensor(np.asarray(obs, np.float32).reshape(1, n_obs), device=policy.device)
        with torch.no_grad():
            if direct:
                features = actor.extract_features(x, actor.features_extractor)
                a = torch.tanh(actor.mu(actor.latent_pi(features)))
            else:
                a = policy._predict(x, deterministic=True)
        action = a.cpu().numpy().reshape(policy.action_space.shape)
        action = (
            policy.unscale_action(action) if policy.squash_output else np.clip(action, low, high)
        )
        return np.asarray(action, dtype=float)

    return act


#: The largest action headroom of layer 1 (:class:`BaseLayerEnv`): its action space is at most
#: [-2, 2], half of which the environment's clip maps to the limits.
MAX_HEADROOM = 1.0


def base_action_space(headroom: float = 0.0) -> spaces.Box:
    """Layer 1's action space: (v, omega) normalised, [-(1 + headroom), 1 + headroom]^2."""
    bound = np.float32(1.0 + headroom)
    return spaces.Box(-bound, bound, shape=(2,), dtype=np.float32)


def clip_base_action(a) -> np.ndarray:
    """pi_base's action as the environment takes it: clipped to [-1, 1] (a policy trained with
    :class:`BaseLayerEnv`'s headroom may command past it; what the layers above observe)."""
    return np.clip(np.asarray(a, dtype=float), -1.0, 1.0)


def policy_headroom(policy) -> float:
    """The headroom a layer-1 policy was trained with, read off its action space: the common
    bound b of a symmetric [-b, b]^2 less 1; or the space's bound less 1 when it is not of
    that form (then :func:`check_policy_spaces` names the mismatch)."""
    high = np.asarray(getattr(policy.action_space, "high", [1.0]), np.float32).ravel()
    low = np.asarray(getattr(policy.action_space, "low", [-1.0]), np.float32).ravel()
    b = float(high[0]) if high.size else 1.0
    if not (np.all(high == high[0]) and np.all(low == -high[0]) and 1.0 <= b <= 1 + MAX_HEADROOM):
        return 0.0
    return b - 1.0


#: ``PreGraspEnv``'s observation bounds before the arm joints: p_x, p_y (m), cos, sin of the
#: object's yaw in B; each arm joint is within +-2 pi (rad). ``tests/test_policy_io.py`` keeps
#: them equal to the environment's own.
_OBS_OBJ_BOUND = (10.0, 10.0, 1.0, 1.0)
#: Layer 3's pre-grasp target with ``pregrasp``: the index into
#: :data:`drake_mm.grasp_motion.PREGRASP_FRACTIONS` (1: half of ``grasp_motion.pregrasp_offset``,
#: 5 cm by default, more than twice the pose noise's sigma at grasping distance).
PREGRASP_TARGET = 1


def layer_spaces(
    layer: str, arm_joints: int, headroom: float = 0.0
) -> tuple[spaces.Box, spaces.Box]:
    """The (observation, action) spaces of the environment that a policy folder's policy
    acts in, without building it.

    Args:
        layer: The policy's folder name: ``layer1`` / ``layer2`` / ``layer3`` (the layers of
            ``ours``: :class:`BaseLayerEnv`, :class:`GraspLayerEnv`, :class:`ArmLayerEnv`),
            ``hrl`` or ``stage1`` / ``stage2`` / ``stage3`` (CL; :class:`rl.hrl_cl.StageEnv`,
            the full observation).
        arm_joints: Pre-actively moved arm joints n (3 or 6).
        headroom: Layer 1's action headroom (:func:`base_action_space`; other layers: none).

    Returns:
        Box spaces (float32): the observation (4 for layer 1, 6 for layer 2, 7 + n for
        layer 3, 4 + n for HRL / CL) and the action in [-1, 1] (2, 1, n; HRL / CL stage 1:
        2, stage 2: 3, stage 3 and HRL: 3 + n).

    Raises:
        ValueError: an unknown layer name or joint count.
    """
    n = len(arm_joint_indices(arm_joints))
    hi = np.r_[_OBS_OBJ_BOUND, np.full(n, 2 * np.pi)].astype(np.float32)  # the full obs
    one = np.ones(3, np.float32)
    obs_hi = {
        "layer1": hi[:4],
        "layer2": np.r_[hi[:4], one[:2]],
        "layer3": np.r_[hi, one],
    }.get(layer, hi)
    actions = {"layer1": 2, "layer2": 1, "layer3": n, "stage1": 2, "stage2": 3}
    actions.update(stage3=3 + n, hrl=3 + n)
    if layer not in actions:
        raise ValueError(f"unknown policy layer {layer!r}; known: {', '.join(actions)}")
    obs_hi = obs_hi.astype(np.float32)
    observation = spaces.Box(-obs_hi, obs_hi, dtype=np.float32)
    if layer == "layer1":
        return observation, base_action_space(headroom)
    return observation, spaces.Box(-1.0, 1.0, shape=(actions[layer],), dtype=np.float32)


def check_policy_spaces(policy, layer: str, arm_joints: int, where) -> None:
    """Raises unless a loaded policy's spaces are those of its layer's environment
    (:func:`layer_spaces`): a policy of another layer, joint count or action scale would act
    on the wrong numbers.

    Args:
        policy: An SB3 policy or model (its ``observation_space`` / ``action_space``).
        where: The policy's folder, for the message.

    Raises:
        CheckpointError: naming the folder, the space and the first mismatch.
    """
    headroom = policy_headroom(policy) if layer == "layer1" else 0.0
    expected = dict(zip(("observation", "action"), layer_spaces(layer, arm_joints, headroom)))
    for kind, want in expected.items():
        got = getattr(policy, f"{kind}_space")
        shape = tuple(getattr(got, "shape", None) or ())
        if shape != want.shape:
            why = f"has shape {shape}, the {layer} environment's has {want.shape}"
        else:
            why = ""
            for bound in ("low", "high"):
                v = np.asarray(getattr(got, bound), np.float32)
                w = getattr(want, bound)
                off = np.flatnonzero(v != w)
                if off.size and not why:
                    i = int(off[0])
                    why = f"has {bound}[{i}] = {v[i]:g}, the {layer} environment's has {w[i]:g}"
            if not why:
                continue
        if layer == "layer1" and kind == "action":
            h_max = f"{MAX_HEADROOM:g}"
            why += f" (a layer-1 policy's may be +-(1 + h) for one headroom h of 0 to {h_max})"
        raise CheckpointError(
            f"policy {where} does not fit the {layer} environment ({arm_joints} arm joints): "
            f"its {kind} space {why}"
        )


class _Layer(gym.Env):
    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)
    terms: tuple[str, ...] = ()

    def __init__(self, env: ActingEnv) -> None:
        super().__init__()
        self.env = env
        self.n_arm = len(env.arm_joints)
        self._obs = np.zeros(4 + self.n_arm, np.float32)

    def _action(self, action, n: int) -> np.ndarray:
        """The layer's own action as n finite numbers, or a ValueError naming the layer."""
        a = np.asarray(action, dtype=float).ravel()
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"{type(self).__name__} action must be {n} finite numbers, got {a.tolist()}"
            )
        return a

    def _reward(self, info: dict) -> float:
        return self.env.rw.scale * float(sum(info["terms"][t] for t in self.terms))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._obs, info = self.env.reset(seed=seed, options=options)
        return self._layer_obs(), info

    def _layer_obs(self) -> np.ndarray:  # each layer defines its own observation
        raise NotImplementedError(f"{type(self).__name__} must define _layer_obs")


class BaseLayerEnv(_Layer):
    """Layer 1: approaching base motion.

    Args:
        reach_sigmas: None: the paper's eq. (2), |IK| paid at every step of an episode that
            runs to the horizon. A number k: the episode ends at the first base pose where the
            true object's IK set is robustly non-empty (:meth:`rl.envs.PreGraspEnv.robust_here`
            with ``k`` sigmas), and eq. (2)'s |IK| term is paid there only, once: the approach
            is then worth more the sooner it reaches a pose the grasp can start from, instead
            of collecting |IK| per step wherever the IK set is large.
        shaping: Layer 1's potential-based shaping toward the nearest robust base pose
            (:class:`rl.reach.ReachShaping`), paid as the term ``reach``; None: none.
        hold: With ``reach_sigmas``, the episode goes on this many steps after the first
            robust pose (|IK| paid there, once, as without), ending early only at a collision
            (eq. (2)'s alpha2; ``info["collided_after_reach"]``): pi_base also learns what to
            do after that pose, where the composite drives on whenever pi_grasp waits. 0: the
            episode ends at that pose, and pi_base never sees a step past it.
        headroom: The layer's action space is [-(1 + h), 1 + h]^2 and its action is clipped
            to the environment's [-1, 1] (:func:`clip_base_action`): a squashed-Gaussian
            policy (SAC) then commands the speed and turn limits with its mean short of the
            squashing's bound, where its entropy term does not pull it back. 0: the
            environment's [-1, 1] as it is.
    """

    terms: tuple[str, ...] = ("approach", "collision", "ik", "time")

    def __init__(
        self,
        env: ActingEnv,
        reach_sigmas: float | None = None,
        shaping: ReachShaping | None = None,
        hold: int = 0,
        headroom: float = 0.0,
    ):
        super().__init__(env)
        if not (math.isfinite(headroom) and 0.0 <= headroom <= MAX_HEADROOM):
            raise ValueError(
                f"BaseLayerEnv headroom must be a number from 0 to {MAX_HEADROOM}, got {headroom!r}"
            )
        if int(hold) != hold or hold < 0:
            raise ValueError(f"BaseLayerEnv hold must be a whole number of steps, got {hold!r}")
        if hold and reach_sigmas is None:
            raise ValueError("BaseLayerEnv hold needs reach_sigmas: it counts steps past the reach")
        self.reach_sigmas = reach_sigmas
        self.hold = int(hold)
        self._hold_left: int | None = None  # steps still to go after the reach; None: not yet
        self.shaping = shaping
        if shaping is not None:
            self.terms = (*self.terms, "reach")
        self.headroom = float(headroom)
        self.observation_space = spaces.Box(env.obs_low[:4], env.obs_high[:4], dtype=np.float32)
        self.action_space = base_action_space(self.headroom)

    def _layer_obs(self):
        return self._obs[:4].copy()

    def reset(self, *, seed=None, options=None):
        out = super().reset(seed=seed, options=options)
        self._hold_left = None
        if self.shaping is not None:
            self.shaping.reset(self.env.scene.base_pose, self.env.scene.object_pose)
        return out

    def step(self, action):
        a = clip_base_action(self._action(action, 2))
        full = np.r_[a, np.zeros(self.n_arm), -1.0]
        self._obs, _, terminated, truncated, info = self.env.step(full)
        if self.shaping is not None:
            scene = self.env.scene
            info["terms"]["reach"] = self.shaping.step(scene.base_pose, scene.object_pose)
        if self.reach_sigmas is not None and self._hold_left is not None:  # past the reach
            info["reached"] = False
            info["terms"]["ik"] = 0.0
            info["collided_after_reach"] = bool(info["collided"])
            self._hold_left -= 1
            if not terminated and self._hold_left == 0:
                terminated, truncated = True, False
        elif self.reach_sigmas is not None:
            reached = not terminated and self.env.robust_here(self.reach_sigmas)
            info["reached"] = reached
            if reached and self.hold:
                self._hold_left = self.hold
            elif reached:
                terminated, truncated = True, False
            else:  # |IK| is paid where the approach ends only
                info["terms"]["ik"] = 0.0
        return self._layer_obs(), self._reward(info), terminated, truncated, info


class GraspLayerEnv(_Layer):
    """Layer 2: grasp decision, with the frozen approaching policy driving the base.

    Args:
        wait_penalty: Also pay eq. (2)'s time penalty tau_time for every step driven on from a
            base pose where the grasp would have succeeded (the shipped ``ours``); the paper's
            eq. (4) alone when False.
        wait_sigmas: With ``wait_penalty``, what "would have succeeded" means. None: the IK
            set of the true object was non-empty there and at the pose one step before (the
            environment's ``wait`` term; a base that reaches the IK set in one stride is not
            charged for its first step there). A number k: the pose the step started from was
            robust by k sigmas (:meth:`rl.envs.PreGraspEnv.robust_here`, what layer 1's
            ``reach_sigmas`` ends at), charged from that first step on.
        grasp_success: Eq. (4)'s grasp term as +alpha4 for a grasp that succeeds and -alpha4
            for one that fails, instead of alpha4 |IK| (which pays pi_grasp for driving on
            while the IK set grows).
        veto_penalty: Under the execution rules, a grasp decision that the grasp check vetoes
            pays -``veto_penalty`` alpha4 (1, True: what a failed grasp costs with
            ``grasp_success``; the term ``vetoed``; the episode goes on, as the robot does).
            Without it (0, False) an attempt the check refuses is free, and pi_grasp learns
            to try at every step near the table, leaving the decision to the check: the same
            policy executed without the rules then grasps early.
    """

    terms: tuple[str, ...] = ("grasp_ik", "no_grasp")

    def __init__(
        self,
        env: ActingEnv,
        pi_base: Policy,
        wait_penalty: bool = False,
        wait_sigmas: float | None = None,
        grasp_success: bool = False,
        veto_penalty: float = 0.0,
    ):
        super().__init__(env)
        if wait_penalty:
            self.terms = (*self.terms, "wait")
        if veto_penalty:
            self.terms = (*self.terms, "vetoed")
        self.veto_penalty = float(veto_penalty)
        self.wait_sigmas = wait_sigmas
        self.grasp_success = grasp_success
        self.pi_base = pi_base
        lo, hi = env.obs_low[:4], env.obs_high[:4]
        self.observation_space = spaces.Box(
            np.r_[lo, -1.0, -1.0].astype(np.float32), np.r_[hi, 1.0, 1.0].astype(np.float32)
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._a_base = np.zeros(2)

    def _layer_obs(self):
        self._a_base = clip_base_action(self.pi_base(self._obs[:4]))
        return np.r_[self._obs[:4], self._a_base].astype(np.float32)

    def step(self, action):
        g = float(self._action(action, 1)[0])
        full = np.r_[self._a_base, np.zeros(self.n_arm), g]
        could = self.wait_sigmas is not None and self.env.robust_here(self.wait_sigmas)
        self._obs, _, terminated, truncated, info = self.env.step(full)
        if self.wait_sigmas is not None:  # replaces the environment's wait term
            drove_on = could and not info["grasped"]
            info["terms"]["wait"] = -self.env.rw.tau_time if drove_on else 0.0
        if self.grasp_success and info["grasped"]:
            alpha4 = self.env.rw.alpha4
            info["terms"]["grasp_ik"] = alpha4 if info["success"] else -alpha4
        if self.veto_penalty:  # grasp_vetoed: the execution rules' decision (absent: none)
            vetoed = info.get("grasp_vetoed")
            info["terms"]["vetoed"] = -self.veto_penalty * self.env.rw.alpha4 if vetoed else 0.0
        return self._layer_obs(), self._reward(info), terminated, truncated, info


class ArmLayerEnv(_Layer):
    """Layer 3: pre-grasp arm motion, with frozen approaching and grasp-decision policies and
    the BP-Net shaped reward (eq. 7).

    Args:
        env: The acting environment.
        pi_base, pi_grasp: The frozen lower layers.
        bpnet: BP-Net of eq. (7); None: no shaped reward.
        pregrasp: Eqs. (6) and (7) measure the gap to the IK solutions' *pre-grasp
            configurations* (the TCP :data:`PREGRASP_TARGET` of ``grasp_motion.pregrasp_offset``
            back along the approach axis) instead of to the solutions: pi_arm pre-positions
            the gripper in front of the grasp, where the collision-checked grasp motion
            (``grasp_motion.path: pregrasp``) closes in along the approach, rather than beside
            the object, where the motion must detour round it. False: the paper's.
    """

    terms = ("arm_grasp", "arm_collision", "arm_shaped")

    def __init__(
        self,
        env: ActingEnv,
        pi_base: Policy,
        pi_grasp: Policy,
        bpnet=None,
        pregrasp: bool = False,
    ):
        super().__init__(env)
        self.pi_base, self.pi_grasp, self.bpnet = pi_base, pi_grasp, bpnet
        self.pregrasp = pregrasp
        lo, hi = env.obs_low, env.obs_high
        self.observation_space = spaces.Box(
            np.r_[lo, -1.0, -1.0, -1.0].astype(np.float32),
            np.r_[hi, 1.0, 1.0, 1.0].astype(np.float32),
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.n_arm,), dtype=np.float32)
        self._a_base, self._a_grasp = np.zeros(2), -1.0

    def _layer_obs(self):
        s_obj = self._obs[:4]
        self._a_base = clip_base_action(self.pi_base(s_obj))
        self._a_grasp = float(np.clip(self.pi_grasp(np.r_[s_obj, self._a_base]), -1, 1)[0])
        return np.r_[self._obs, self._a_base, self._a_grasp].astype(np.float32)

    def predicted_grasp_base_pose(self) -> np.ndarray:
        """BP-Net's base pose for grasping, in W, from the current observation."""
        return self.bpnet.grasp_base_pose(self.env.scene.base_pose, self._obs[:4])

    def _shaped(self) -> float:
        """Eq. (7) for the state after the step: IK set at BP-Net's predicted grasp base pose
        (object at the current estimate), gap in the infinity norm over s_arm."""
        env = self.env
        base = self.bpnet.grasp_base_pose(env.scene.base_pose, self._obs[:4])
        sols = self._targets(base, env.object_estimate_world())
        if len(sols) == 0:
            return 0.0
        return env.rw.alpha7 / (1.0 + env.arm_gap(sols))

    def _targets(self, base_pose, object_pose) -> np.ndarray:
        """The configurations eqs. (6) and (7) measure s_arm against (see ``pregrasp``)."""
        if self.pregrasp:
            return self.env.pregrasp_configurations(base_pose, object_pose, PREGRASP_TARGET)
        return self.env.ik_solutions(base_pose, object_pose)

    def step(self, action):
        a = self._action(action, self.n_arm)
        full = np.r_[self._a_base, a, self._a_grasp]
        self._obs, _, terminated, truncated, info = self.env.step(full)
        if self.bpnet is not None and not info["grasped"] and not info["collided"]:
            info["terms"]["arm_shaped"] = self._shaped()  # the environment leaves it 0
        if self.pregrasp and info["grasped"] and info["terms"]["arm_grasp"]:
            # Eq. (6) at the grasp (the robot did not move): toward the true pre-grasps.
            scene = self.env.scene
            targets = self._targets(scene.base_pose, scene.object_pose)
            gap = self.env.arm_gap(targets, self.env.decision_arm)
            info["terms"]["arm_grasp"] = self.env.rw.alpha5 / (1.0 + gap)
        return self._layer_obs(), self._reward(info), terminated, truncated, info


__all__ = [
    "MAX_HEADROOM",
    "ArmLayerEnv",
    "BaseLayerEnv",
    "GraspLayerEnv",
    "base_action_space",
    "check_policy_spaces",
    "clip_base_action",
    "frozen",
    "layer_spaces",
    "policy_headroom",
    "pose_from_obs",
]

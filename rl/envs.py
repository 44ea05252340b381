"""The Drake-backed gymnasium environment of pre-grasp approaching (paper Sections III-IV).

``PreGraspEnv`` steps the foundation's :class:`~drake_mm.stepped.SteppedScene` (the same Drake
Diagram the planners drive). ``arm_joints`` selects the pre-active arm: 6 (default, the shipped
``ours``) commands and observes all six joints; 3 (the paper, ``ours-3j``) only shoulder pan,
shoulder lift and elbow. With n arm joints:

* observation (4 + n): s_obj, the noisy object pose in the base frame fed as
  (x, y, cos psi, sin psi), and s_arm, the n joint angles;
* action (Box(3 + n) in [-1, 1]): a_base = (v, omega) with v in [0, v_max] (forward only, as
  the authors' code) and omega in [-omega_max, omega_max]; a_arm = n joint-velocity commands
  scaled to each joint's ``arm.velocity_max``; a_grasp (last) = grasp when the relaxed grasp
  score (a + 1) / 2 exceeds ``rewards.tau_grasp``.

The horizon is ``control.horizon`` steps (``truncated``); a collision or a grasp ends the
episode (``terminated``).

Every raw reward term of eqs. (2), (4), (6), (7) is returned in ``info["terms"]`` (unscaled),
plus ``wait``: the time penalty -tau_time of a step that drives on although the IK set of the
true object pose was already robustly non-empty where the robot stood — non-empty there and at
the pose one step before (the shipped layer 2 pays it);
the reward is their sum times ``rewards.scale``. The layer wrappers in :mod:`rl.layers`
re-weight the terms per layer.

The environment computes the world and the rewards only. What ``ours`` does at execution time
(the grasp check, eager grasp, last-step servo, base lookahead) are the execution rules of
:mod:`drake_mm.execution`, put on top by :class:`rl.execution.SupervisedEnv`; the BP-Net
shaped reward of layer 3 is added by its layer wrapper (:class:`rl.layers.ArmLayerEnv`).
:meth:`PreGraspEnv.execute` carries out a decoded :class:`~drake_mm.execution.Command`.
"""

import dataclasses as dc

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from drake_mm.config import Scenario, load_scenario
from drake_mm.execution import REACH, Command
from drake_mm.grasp_motion import GraspMotionPlanner
from drake_mm.ik_set import IkSetSolver
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import sample_scene
from drake_mm.se2 import compose, relative
from drake_mm.station import make_station
from drake_mm.stepped import SteppedScene
from drake_mm.timing import gap_to_solutions

ENV_ID = "drake_mm/PreGrasp-v0"
ARM_JOINT_SETS = {
    3: (0, 1, 2),  # shoulder pan, shoulder lift, elbow (the paper)
    6: (0, 1, 2, 3, 4, 5),  # all six (the shipped ``ours``)
}


def arm_joint_indices(n: int) -> tuple[int, ...]:
    """Indices of the pre-actively moved joints for ``arm_joints = n`` (3 or 6)."""
    try:
        return ARM_JOINT_SETS[int(n)]
    except (KeyError, ValueError, TypeError):
        raise ValueError(f"arm_joints must be 3 or 6, got {n!r}") from None


TERMS = (
    "approach",
    "collision",
    "ik",
    "time",
    "grasp_ik",
    "no_grasp",
    "arm_grasp",
    "arm_collision",
    "arm_shaped",
    "wait",
)


def obs_from_pose(pose_BO: np.ndarray) -> np.ndarray:
    """s_obj features (x, y, cos psi, sin psi) of a planar pose (..., 3)."""
    p = np.asarray(pose_BO, dtype=float)
    return np.stack([p[..., 0], p[..., 1], np.cos(p[..., 2]), np.sin(p[..., 2])], axis=-1)


def pose_from_obs(s_obj: np.ndarray) -> np.ndarray:
    """Planar pose (x, y, psi) from s_obj features (..., 4)."""
    s = np.asarray(s_obj, dtype=float)
    return np.stack([s[..., 0], s[..., 1], np.arctan2(s[..., 3], s[..., 2])], axis=-1)


@dc.dataclass
class StepInfo:
    """What one environment step reports besides the observation."""

    terms: dict
    ik_count: int
    collided: bool
    categories: list
    grasped: bool
    success: bool
    nav_time: float
    manip_time: float | None

    def as_dict(self) -> dict:
        """The info dict of ``step``: ``dataclasses.asdict`` without its recursive deep copy
        (the containers are copied one level, which is all they have)."""
        out = dict(vars(self))
        out["terms"], out["categories"] = dict(self.terms), list(self.categories)
        return out


class PreGraspEnv(gym.Env):
    """Pre-grasp approaching of the mobile UR5e.

    Args:
        scenario: The scenario (default: ``load_scenario()``).
        noise_scale: Multiplies the scenario's pose noise (0 = ground truth).
        arm_joints: 6 or 3 pre-actively moved arm joints (see the module docstring).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(
        self,
        scenario: Scenario | None = None,
        noise_scale: float = 1.0,
        arm_joints: int = 6,
    ):
        super().__init__()
        self.arm_joints = arm_joint_indices(arm_joints)
        n = len(self.arm_joints)
        self.scenario = scenario or load_scenario()
        self.station = make_station(self.scenario)
        noise = PoseNoiseModel.from_config(self.scenario.noise, noise_scale)
        self.scene = SteppedScene(self.station, noise)
        self.solver = IkSetSolver(self.station)
        self.grasp_motion = GraspMotionPlanner(self.station, self.solver)
        self.rw = self.scenario.rewards
        self.horizon = self.scenario.control.horizon
        hi = np.r_[10.0, 10.0, 1.0, 1.0, np.full(n, 2 * np.pi)].astype(np.float32)
        self.obs_low, self.obs_high = -hi, hi
        self.observation_space = spaces.Box(-hi, hi, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3 + n,), dtype=np.float32)
        arm = self.scenario.arm
        self.v_arm, self.a_arm = arm.velocity_limits(), arm.acceleration_limits()
        self._obs_pose = np.zeros(3)
        self._ik_here = 0  # |IK| for the true object at the current base pose
        self._ik_before = 0  # ... and at the base pose one step earlier
        self.last_info: StepInfo | None = None
        #: The arm configuration at the last grasp decision (before any braking).
        self.decision_arm: np.ndarray | None = None

    # -- helpers ----------------------------------------------------------------------------
    def ik_count(self, base_pose=None) -> int:
        """|IK| for the true object pose at a base pose (default: the current one)."""
        sim = self.scene
        base = sim.base_pose if base_pose is None else np.asarray(base_pose, float)
        if np.hypot(*(base[:2] - sim.object_pose[:2])) > REACH:
            return 0
        return self.solver.compute(base, sim.object_pose, reasons=False).count

    def ik_solutions(self, base_pose, object_pose) -> np.ndarray:
        """IK solutions (K, 6) at a base pose for an object pose (both planar, in W)."""
        base = np.asarray(base_pose, float)
        obj = np.asarray(object_pose, float)
        if np.hypot(*(base[:2] - obj[:2])) > REACH:
            return np.zeros((0, 6))
        return self.solver.compute(base, obj, reasons=False).all_solutions()

    def pregrasp_configurations(self, base_pose, object_pose, k: int = 1) -> np.ndarray:
        """Pre-grasp configurations (K, 6) of the IK solutions at a base pose for an object pose
        (both planar, in W): per solution, the nearest analytic branch with the TCP
        ``PREGRASP_FRACTIONS[k]`` x ``grasp_motion.pregrasp_offset`` back along the grasp's
        approach axis (:meth:`GraspMotionPlanner.pregrasp_configuration`); solutions without
        one are left out."""
        base = np.asarray(base_pose, float)
        obj = np.asarray(object_pose, float)
        if np.hypot(*(base[:2] - obj[:2])) > REACH:
            return np.zeros((0, 6))
        ik_set = self.solver.compute(base, obj, reasons=False)
        out = [
            q_p
            for g, grasp in enumerate(ik_set.grasps)
            for q_g in grasp.solutions
            if (q_p := self.grasp_motion.pregrasp_configuration(ik_set, g, q_g, k)) is not None
        ]
        return np.asarray(out, float).reshape(-1, 6)

    def robust_here(self, sigmas: float) -> bool:
        """Whether the IK set at the current base pose is non-empty for the *true* object pose
        and for it moved by +-``sigmas`` noise standard deviations (at the true distance) along
        x, y and yaw of the base frame: the ground-truth counterpart of the grasp check, for
        rewards only (the robot never sees it)."""
        sim = self.scene
        base = sim.base_pose
        rel = relative(base, sim.object_pose)
        if np.hypot(rel[0], rel[1]) > REACH:
            return False
        return all(
            self.solver.any_solution(base, compose(base, rel + d))
            for d in sim.noise.shifts(rel, sigmas)
        )

    @property
    def estimate(self) -> np.ndarray:
        """The latest noisy object pose estimate, in the base frame (x, y, psi)."""
        return self._obs_pose.copy()

    def object_estimate_world(self) -> np.ndarray:
        """The latest noisy object pose estimate, in W."""
        return compose(self.scene.base_pose, self._obs_pose)

    def _obs(self) -> np.ndarray:
        o = np.r_[obs_from_pose(self._obs_pose), self.scene.q_arm[list(self.arm_joints)]]
        return np.clip(o, self.obs_low, self.obs_high).astype(np.float32)

    # -- gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scene = sample_scene(self.scenario.sampler, self.np_random)
        noise_rng = np.random.default_rng(int(self.np_random.integers(0, 2**63 - 1)))
        if options and "scene" in options:
            scene = options["scene"]
            noise_rng = scene.rng()
        self._obs_pose = self.scene.reset(scene, rng=noise_rng)
        self._ik_here, self._ik_before = self.ik_count(), 0
        self.last_info = None
        return self._obs(), {"scene": scene}

    def decode(self, action: np.ndarray) -> Command:
        """The command (v, omega, qdot (6,), grasp) of a normalised action (3 + n,)."""
        a = np.asarray(action, dtype=float)
        n_act = 3 + len(self.arm_joints)
        if a.shape != (n_act,) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"action must be {n_act} finite numbers in [-1, 1], got {a.ravel().tolist()}"
            )
        a = np.clip(a, -1.0, 1.0)
        sc = self.scenario
        v = (a[0] + 1.0) / 2.0 * sc.base.v_max
        omega = a[1] * sc.base.omega_max
        j = list(self.arm_joints)
        qdot = np.zeros(6)
        qdot[j] = a[2:-1] * self.v_arm[j]
        grasp = (a[-1] + 1.0) / 2.0 > self.rw.tau_grasp
        return Command(float(v), float(omega), qdot, bool(grasp))

    def arm_gap(self, solutions: np.ndarray, q: np.ndarray | None = None) -> float:
        """Infinity-norm gap of eqs. (6), (7) between s_arm and the nearest IK solution (over
        its 2 pi-equivalents), on the pre-actively moved joints; +inf without solutions."""
        st = self.station
        q = self.scene.q_arm if q is None else q
        return gap_to_solutions(q, solutions, self.arm_joints, st.arm_lower, st.arm_upper)

    def step(self, action):
        return self.execute(self.decode(action))

    def execute(self, command: Command):
        """One control step under a decoded command (gymnasium's ``step`` after decoding):
        a grasp ends the episode where the robot stands (no motion this step); otherwise the
        scene drives (v, omega, qdot) for one step. Returns gymnasium's five values."""
        v, omega, qdot, grasp = command
        sim, rw = self.scene, self.rw
        d_before = np.hypot(*(sim.base_pose[:2] - sim.object_pose[:2]))
        terms = dict.fromkeys(TERMS, 0.0)
        manip_time: float | None = None
        success = False
        if grasp:
            # Eq. (6): the solution closest to s_arm at the decision.
            self.decision_arm = sim.q_arm.copy()
            # Under accel_limited arm / base dynamics the robot first comes to rest (a no-op
            # under instant); the grasp is planned where it stopped.
            brake_time, contacts = sim.brake()
            braked = sorted({c.category for c in contacts})
            collided, cats = bool(contacts), [f"braking: {', '.join(braked)}"] if contacts else []
            base, obj = sim.base_pose, sim.object_pose
            far = np.hypot(*(base[:2] - obj[:2])) > REACH
            ik_set = None if far else self.solver.compute(base, obj, reasons=False)
            sols = np.zeros((0, 6)) if ik_set is None else ik_set.all_solutions()
            n_ik = len(sols)
            terms["grasp_ik"] = rw.alpha4 * n_ik
            gap = self.arm_gap(sols, self.decision_arm)
            if n_ik and not collided:
                motion = self.grasp_motion.plan(base, obj, sim.q_arm, ik_set)
                terms["arm_grasp"] = rw.alpha5 / (1.0 + gap)
                if motion.ok:
                    manip_time, success = brake_time + motion.time, True
                else:  # grasp_motion.path pregrasp: no collision-free grasp motion
                    collided, cats = True, [f"grasp motion: {motion.collision}"]
            if {"base-table", "arm-table"} & set(braked):
                terms["collision"] = rw.alpha2
            if {"arm-self", "arm-base"} & set(braked):
                terms["arm_collision"] = rw.alpha6
            self._obs_pose = sim.observe()
        else:
            r = sim.step(v, omega, qdot)
            self._obs_pose = r.observation
            collided, cats = r.collided, sorted(r.categories())
            n_ik = 0 if collided else self.ik_count()
            d_after = np.hypot(*(sim.base_pose[:2] - sim.object_pose[:2]))
            terms["approach"] = rw.alpha1 * (d_before - d_after)
            terms["ik"] = rw.alpha3 * n_ik
            terms["time"] = -rw.tau_time
            if self._ik_here > 0 and self._ik_before > 0:  # it could have grasped, robustly
                terms["wait"] = -rw.tau_time
            self._ik_here, self._ik_before = n_ik, self._ik_here
            if {"base-table", "arm-table"} & set(cats):
                terms["collision"] = rw.alpha2
            if {"arm-self", "arm-base"} & set(cats):
                terms["arm_collision"] = rw.alpha6
        terminated = grasp or collided
        truncated = not terminated and sim.steps >= self.horizon
        if truncated:
            terms["no_grasp"] = rw.no_grasp_penalty
        info = StepInfo(terms, int(n_ik), collided, cats, grasp, success, sim.time, manip_time)
        self.last_info = info
        reward = rw.scale * sum(terms.values())
        return self._obs(), float(reward), bool(terminated), bool(truncated), info.as_dict()

    # -- convenience ------------------------------------------------------------------------
    def object_in_base(self) -> np.ndarray:
        return relative(self.scene.base_pose, self.scene.object_pose)

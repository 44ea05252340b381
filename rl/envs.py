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

With ``grasp_check`` (the shipped ``ours`` at execution time), a grasp decision is carried out
only if the IK set at the current base pose is non-empty for the robot's *own estimate* of the
object and for the estimate moved by ``GRASP_CHECK_SIGMAS`` standard deviations of the noise
model along each of x, y and yaw (seven IK sets: the IK the grasp motion needs anyway, made
robust to the estimate's error); otherwise the step drives on with the same a_base and the arm
held still, and ``info["grasp_vetoed"]`` is True. With ``stall_grasp`` as well, a base that
has stopped approaching (moved less than ``STALL_DISTANCE`` in its last step) grasps where that
check passes, whatever pi_grasp says (``info["grasp_on_stall"]``). With ``eager_grasp`` (the
shipped ``ours``), the robot grasps at the first base pose where that check passes, whatever
pi_grasp says (``info["grasp_eager"]``): driving on from there costs a whole control step and
the arm gains nothing it could not do in the grasp motion itself. With ``final_servo`` as
well, the step after which that check is predicted to pass (the base pose the commanded
(v, omega) reaches, with the current estimate) is the last one, so pi_arm's command on it is
replaced by a servo toward the fastest IK solution for the estimate at that pose: the joint
velocities that reach it in one step (within the velocity limits), scaled by the largest of
``SERVO_FRACTIONS`` whose straight joint path, sampled at the collision substeps along the
base's path, is collision free with the object at the estimate and at each of its +-2 sigma
shifts (``info["arm_servo"]``: the fraction used, 0 where none is free or none is needed).
pi_arm was trained to pre-position the arm during the drive; on the last step the robot knows
where it will stop, so the arm can head for the grasp itself. With ``base_lookahead`` as well,
a step from which some command of the ``LOOKAHEAD_GRID`` or pi_base's own (v, omega) reaches a
base pose where the check passes (a grid command also along a base path that is collision free
with the arm held, for the estimate and its shifts) takes, of those, the command that leaves
the least grasp time after a full one-step servo toward that pose (pi_base's on ties;
``info["base_lookahead"]`` where it is not pi_base's): pi_base slows down in front of the
table where one more step would already do, and parks where its own arm is not heading.
None of these uses ground truth.
"""

import dataclasses as dc

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from drake_mm.config import Scenario, load_scenario
from drake_mm.ik_set import IkSetSolver
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import sample_scene
from drake_mm.se2 import compose, relative
from drake_mm.station import make_station
from drake_mm.stepped import SteppedScene, integrate_unicycle
from drake_mm.timing import gap_to_solutions, grasp_time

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

GRASP_CHECK_SIGMAS = 2.0  # margin of the grasp check, in noise standard deviations
STALL_DISTANCE = 0.01  # m in one control step: the base has stopped approaching
SERVO_FRACTIONS = (1.0, 0.75, 0.5, 0.25)  # of the last-step servo, tried largest first
LOOKAHEAD_GRID = (3, 5)  # normalised (a_v, a_omega) values in [-1, 1] the lookahead tries
_REACH = 1.45  # base-centre distance to the object beyond which |IK| = 0 (IRM radius_max)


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
    grasp_vetoed: bool = False
    grasp_on_stall: bool = False
    grasp_eager: bool = False
    arm_servo: float = 0.0
    base_lookahead: bool = False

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
        shaping: Optional callable ``(env) -> float`` giving the raw shaped term r_arm^s of
            eq. (7) for the current state (set by the layer-3 wrapper; 0 when None).
        arm_joints: 6 or 3 pre-actively moved arm joints (see the module docstring).
        grasp_check: Carry out a grasp decision only where the IK set for the object estimate
            is robustly non-empty (see the module docstring).
        stall_grasp: With ``grasp_check``, grasp where the base has stopped and the check
            passes.
        eager_grasp: With ``grasp_check``, grasp wherever the check passes.
        final_servo: With ``eager_grasp``, servo the arm toward the grasp on the step after
            which the check is predicted to pass.
        base_lookahead: With ``final_servo``, drive to the pose where the check passes that
            is reachable in one step and leaves the servoed arm the least grasp time.
    """

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(
        self,
        scenario: Scenario | None = None,
        noise_scale: float = 1.0,
        shaping=None,
        arm_joints: int = 6,
        grasp_check: bool = False,
        stall_grasp: bool = False,
        eager_grasp: bool = False,
        final_servo: bool = False,
        base_lookahead: bool = False,
    ):
        super().__init__()
        self.arm_joints = arm_joint_indices(arm_joints)
        n = len(self.arm_joints)
        self.scenario = scenario or load_scenario()
        self.station = make_station(self.scenario)
        noise = PoseNoiseModel.from_config(self.scenario.noise, noise_scale)
        self.scene = SteppedScene(self.station, noise)
        self.solver = IkSetSolver(self.station)
        self.rw = self.scenario.rewards
        self.shaping = shaping
        self.grasp_check = bool(grasp_check)
        self.stall_grasp = bool(stall_grasp)
        self.eager_grasp = bool(eager_grasp)
        self.final_servo = bool(final_servo)
        if (self.stall_grasp or self.eager_grasp) and not self.grasp_check:
            raise ValueError("stall_grasp and eager_grasp need grasp_check=True")
        self.base_lookahead = bool(base_lookahead)
        if self.final_servo and not self.eager_grasp:
            raise ValueError("final_servo needs eager_grasp=True")
        if self.base_lookahead and not self.final_servo:
            raise ValueError("base_lookahead needs final_servo=True")
        self._stalled = False
        self.horizon = self.scenario.control.horizon
        hi = np.r_[10.0, 10.0, 1.0, 1.0, np.full(n, 2 * np.pi)].astype(np.float32)
        self.obs_low, self.obs_high = -hi, hi
        self.observation_space = spaces.Box(-hi, hi, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3 + n,), dtype=np.float32)
        arm = self.scenario.arm
        self.v_arm, self.a_arm = arm.velocity_limits(), arm.acceleration_limits()
        self._obs_pose = np.zeros(3)
        self._shifts_cache: tuple | None = None
        self._ik_memo: dict[tuple, np.ndarray] = {}
        self._ik_here = 0  # |IK| for the true object at the current base pose
        self._ik_before = 0  # ... and at the base pose one step earlier
        self.last_info: StepInfo | None = None

    # -- helpers ----------------------------------------------------------------------------
    def ik_count(self, base_pose=None) -> int:
        """|IK| for the true object pose at a base pose (default: the current one)."""
        sim = self.scene
        base = sim.base_pose if base_pose is None else np.asarray(base_pose, float)
        if np.hypot(*(base[:2] - sim.object_pose[:2])) > _REACH:
            return 0
        return self.solver.compute(base, sim.object_pose, reasons=False).count

    def ik_solutions(self, base_pose, object_pose) -> np.ndarray:
        """IK solutions (K, 6) at a base pose for an object pose (both planar, in W); the
        answers of one step are remembered (the rules ask for the same sets repeatedly)."""
        base = np.asarray(base_pose, float)
        obj = np.asarray(object_pose, float)
        key = (*base, *obj)
        hit = self._ik_memo.get(key)
        if hit is not None:
            return hit
        if np.hypot(*(base[:2] - obj[:2])) > _REACH:
            sols = np.zeros((0, 6))
        else:
            sols = self.solver.compute(base, obj, reasons=False).all_solutions()
        sols.setflags(write=False)
        self._ik_memo[key] = sols
        return sols

    def object_estimate_world(self) -> np.ndarray:
        """The latest noisy object pose estimate, in W."""
        return compose(self.scene.base_pose, self._obs_pose)

    def estimate_and_shifts(self, sigmas: float = GRASP_CHECK_SIGMAS) -> list[np.ndarray]:
        """The object estimate in W, then the estimate moved by +-``sigmas`` noise standard
        deviations along x, y and yaw of the current base frame (up to 7 poses)."""
        est, base = self._obs_pose, self.scene.base_pose
        key = (sigmas, *est, *base)
        if self._shifts_cache is not None and self._shifts_cache[0] == key:
            return self._shifts_cache[1]
        s_xy, s_yaw = self.scene.noise.sigmas(np.hypot(est[0], est[1]))
        shifts = [np.zeros(3)]
        for axis, s in ((0, s_xy), (1, s_xy), (2, s_yaw)):
            if s > 0:
                for sign in (-1.0, 1.0):
                    shifts.append(sign * sigmas * s * np.eye(3)[axis])
        poses = [compose(base, est + d) for d in shifts]
        self._shifts_cache = (key, poses)
        return poses

    def grasp_is_robust(self, sigmas: float = GRASP_CHECK_SIGMAS, base_pose=None) -> bool:
        """Whether the IK set at a base pose (default: here) is non-empty for the object
        estimate and for each of its shifts (:meth:`estimate_and_shifts`)."""
        base = self.scene.base_pose if base_pose is None else np.asarray(base_pose, float)
        return all(len(self.ik_solutions(base, o)) > 0 for o in self.estimate_and_shifts(sigmas))

    def _servo_velocity(self, sols: np.ndarray) -> np.ndarray:
        """Joint velocities (6,) of the full one-step servo from the current arm toward the
        fastest of the IK solutions ``sols`` (within the velocity limits; only the pre-actively
        moved joints)."""
        sim, st = self.scene, self.station
        q = sim.q_arm
        target = grasp_time(q, sols, self.v_arm, self.a_arm, st.arm_lower, st.arm_upper).target
        j = list(self.arm_joints)
        qdot = np.zeros(6)
        qdot[j] = np.clip((target - q)[j] / sim.dt, -self.v_arm[j], self.v_arm[j])
        return qdot

    def _path_collides(self, v: float, omega: float, qdot: np.ndarray, objects) -> bool:
        """Whether the step under (v, omega, qdot) from here collides at any collision substep
        with the object at any of ``objects`` (the same instants and clipping as the step)."""
        sim, st = self.scene, self.station
        start, q0 = sim.base_pose, sim.q_arm
        for k in range(1, sim.substeps + 1):
            t = sim.dt * k / sim.substeps
            pose = integrate_unicycle(start, v, omega, t)
            q = np.clip(q0 + qdot * t, st.arm_lower, st.arm_upper)
            if any(self.solver.in_collision(pose, o, q) for o in objects):
                return True
        return False

    def servo_left(self, end_pose, objects) -> float:
        """Grasp time (s) the full one-step servo toward ``end_pose`` would leave (path
        collisions ignored), for the estimate (``objects[0]``) and the current arm."""
        st = self.station
        sols = self.ik_solutions(end_pose, objects[0])
        q_end = self.scene.q_arm + self._servo_velocity(sols) * self.scene.dt
        return grasp_time(q_end, sols, self.v_arm, self.a_arm, st.arm_lower, st.arm_upper).time

    def lookahead_command(self, v: float, omega: float) -> tuple[float, float] | None:
        """The one-step base lookahead (module docstring): the (v, omega) to take instead of
        pi_base's, or None to keep pi_base's."""
        sim, sc = self.scene, self.scenario
        est = self._obs_pose
        if np.hypot(est[0], est[1]) > _REACH + sc.base.v_max * sim.dt:
            return None
        start = sim.base_pose.copy()
        n_v, n_w = LOOKAHEAD_GRID
        grid = np.array([(a, b) for a in np.linspace(-1, 1, n_v) for b in np.linspace(-1, 1, n_w)])
        # pi_base's own command first: it is kept on ties.
        v_c = np.r_[v, (grid[:, 0] + 1.0) / 2.0 * sc.base.v_max]
        w_c = np.r_[omega, grid[:, 1] * sc.base.omega_max]
        ends = np.array([integrate_unicycle(start, a, b, sim.dt) for a, b in zip(v_c, w_c)])
        objects = self.estimate_and_shifts()
        # Necessary for the check, for every command at once: an IK branch for the estimate.
        candidates = np.flatnonzero(self.solver.reachable(ends, objects[0]))
        best: tuple[float, int] | None = None
        for k in candidates:
            if not self.grasp_is_robust(base_pose=ends[k]):
                continue
            # pi_base's own path is checked by the step itself; a grid one with the arm held.
            if k > 0 and self._path_collides(v_c[k], w_c[k], np.zeros(6), objects):
                continue
            left = self.servo_left(ends[k], objects)
            if best is None or left < best[0] - 1e-9:
                best = (left, int(k))
        if best is None or best[1] == 0:
            return None
        return float(v_c[best[1]]), float(w_c[best[1]])

    def servo_command(self, v: float, omega: float) -> tuple[np.ndarray, float] | None:
        """The last-step arm servo (module docstring): (qdot (6,), fraction), or None if the
        check is not predicted to pass after this step, or no fraction's path is free."""
        sim = self.scene
        pred = integrate_unicycle(sim.base_pose, v, omega, sim.dt)
        if not self.grasp_is_robust(base_pose=pred):
            return None
        objects = self.estimate_and_shifts()
        full = self._servo_velocity(self.ik_solutions(pred, objects[0]))
        for fraction in SERVO_FRACTIONS:
            qdot = fraction * full
            if not self._path_collides(v, omega, qdot, objects):
                return qdot, fraction
        return None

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
        self._stalled = False
        self.last_info = None
        return self._obs(), {"scene": scene}

    def decode(self, action: np.ndarray) -> tuple[float, float, np.ndarray, bool]:
        """(v, omega, qdot (6,), grasp) of a normalised action (3 + n,)."""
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
        return v, omega, qdot, bool(grasp)

    def arm_gap(self, solutions: np.ndarray, q: np.ndarray | None = None) -> float:
        """Infinity-norm gap of eqs. (6), (7) between s_arm and the nearest IK solution (over
        its 2 pi-equivalents), on the pre-actively moved joints; +inf without solutions."""
        st = self.station
        q = self.scene.q_arm if q is None else q
        return gap_to_solutions(q, solutions, self.arm_joints, st.arm_lower, st.arm_upper)

    def step(self, action):
        v, omega, qdot, grasp = self.decode(action)
        self._ik_memo.clear()  # answers of the previous step's rules
        sim, rw = self.scene, self.rw
        d_before = np.hypot(*(sim.base_pose[:2] - sim.object_pose[:2]))
        terms = dict.fromkeys(TERMS, 0.0)
        manip_time: float | None = None
        success = vetoed = False
        stalled = eager = False
        servo, lookahead = 0.0, False
        if grasp and self.grasp_check:
            vetoed = not self.grasp_is_robust()
            grasp = not vetoed
        elif (self.eager_grasp or (self.stall_grasp and self._stalled)) and self.grasp_is_robust():
            # Robust here: the base has stopped (stall), or every further step only adds time.
            grasp = True
            stalled = self.stall_grasp and self._stalled
            eager = not stalled
        if grasp:
            # The grasp decision ends the episode where the robot stands; no motion this step.
            sols = self.ik_solutions(sim.base_pose, sim.object_pose)
            n_ik = len(sols)
            terms["grasp_ik"] = rw.alpha4 * n_ik
            if n_ik:
                st = self.station
                manip_time = grasp_time(
                    sim.q_arm, sols, self.v_arm, self.a_arm, st.arm_lower, st.arm_upper
                ).time
                # Eq. (6): the solution closest to the current s_arm.
                terms["arm_grasp"] = rw.alpha5 / (1.0 + self.arm_gap(sols))
                success = True
            collided, cats = False, []
            self._obs_pose = sim.observe()
        else:
            # A vetoed grasp drives on with a_base and holds the arm where pi_arm put it.
            if self.base_lookahead and not vetoed:
                base_command = self.lookahead_command(v, omega)
                if base_command is not None:
                    (v, omega), lookahead = base_command, True
            if self.final_servo:
                command = self.servo_command(v, omega)
                if command is not None:
                    qdot, servo = command
            before = sim.base_pose.copy()
            r = sim.step(v, omega, np.zeros(6) if vetoed else qdot)
            moved = sim.base_pose - before
            self._stalled = bool(np.hypot(moved[0], moved[1]) < STALL_DISTANCE)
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
            if self.shaping is not None and not collided:
                terms["arm_shaped"] = float(self.shaping(self))
        terminated = grasp or collided
        truncated = not terminated and sim.steps >= self.horizon
        if truncated:
            terms["no_grasp"] = rw.no_grasp_penalty
        info = StepInfo(
            terms,
            int(n_ik),
            collided,
            cats,
            grasp,
            success,
            sim.time,
            manip_time,
            vetoed,
            stalled,
            eager,
            servo,
            lookahead,
        )
        self.last_info = info
        reward = rw.scale * sum(terms.values())
        return self._obs(), float(reward), bool(terminated), bool(truncated), info.as_dict()

    # -- convenience ------------------------------------------------------------------------
    def object_in_base(self) -> np.ndarray:
        return relative(self.scene.base_pose, self.scene.object_pose)

"""Execution rules: what a method does with its commands between deciding and acting.

A method decides a command each control step — a base twist (v, omega), arm joint velocities,
a grasp or not. The :class:`Supervisor` may change it before the stepped scene carries it out,
by the rules of the scenario's ``execution`` block (:class:`~drake_mm.config.ExecutionConfig`).
The rules are written once, here, and offered to every method: the learned policies take them
through :class:`rl.execution.SupervisedEnv`, the planners through their executor
(:mod:`optimization.executor`, the ``-servo`` methods). With k = ``execution.sigmas``:

* ``grasp_check``: a grasp decision is carried out only if the IK set at the current base pose
  is non-empty for the robot's *own estimate* of the object and for the estimate moved by +-k
  standard deviations of the noise model along each of x, y and yaw of the base frame (seven
  IK sets: the IK the grasp motion needs anyway, made robust to the estimate's error);
  otherwise the step drives on with the same base command and the arm held still (vetoed).
* ``veto_guard``: a vetoed step's base command, with the arm held, is scaled by the largest of
  1 and ``execution.servo_fractions`` whose base path, sampled at the collision substeps, is
  collision free with the object at the estimate and at each of its +-k sigma shifts and, where
  the servo has moved the arm, keeps the servo's clearance from the estimate (``final_servo``
  below; since 2026-12-25) (0, the
  base stopping for the step, where none is): the drive-on of a veto comes where the method
  meant to stop, often with the arm already servoed toward the grasp, and it must not carry
  that arm into the table or the object (between the shifts, the servoed arm touched the
  object in 1 of 500 scenes of seed 5772 for a policy trained with ``--layer1-headroom``).
* ``stall_grasp``: a base that has stopped approaching (moved less than
  ``execution.stall_distance`` in its last step) grasps where the check passes.
* ``eager_grasp``: the robot grasps at the first base pose where the check passes: driving on
  from there costs a whole control step and the arm gains nothing it could not do in the
  grasp motion itself.
* ``final_servo``: on the step after which the check is predicted to pass (the base pose the
  commanded (v, omega) reaches, with the current estimate), the arm command is replaced by a
  servo toward the grasp for the estimate at that pose. Its candidate steps: the joint
  velocities that reach the fastest IK solution in one step (within the velocity limits),
  scaled by each of ``execution.servo_fractions``, and those that head in one step for each IK
  solution's *standoff* configurations, the TCP ``execution.servo_standoffs`` back along the
  grasp's approach axis (:func:`~drake_mm.grasp_motion.standoff_configuration`). It takes, of
  the candidates whose straight joint path, sampled at the collision substeps along the base's
  path, is collision free with the object at the estimate and at each of its
  ``execution.servo_sigmas`` shifts, the one that leaves the least grasp time for the
  estimate — and none (the method's arm command) where every free one leaves more than the
  arm held. The arm was pre-positioned during the drive; on the last step the robot knows
  where it will stop, so the arm can head for the grasp itself. (The fractions alone, the
  servo until 2026-12-25, stopped short of the grasp on almost every last step: the grasp
  configuration itself lies within the margin of the estimate's shifts, the fingers about
  the object, so the straight path's end collides; a standoff in front of the grasp is free.)
  The servo is undone where its prediction fails: a later step that neither grasps nor
  servos (the new estimate did not confirm the grasp) moves the arm straight back toward
  where the method left it (within the velocity limits), the base command scaled by the
  largest of 1 and ``execution.servo_fractions`` (then 0) whose path with the arm moving back
  is free for the estimate and its shifts and keeps the servo's clearance from the estimate
  (since 2026-12-25: the way back starts next to the object, where a path between the shifts
  touched it in 1 of 500 scenes of seed 777) — the arm held and the base guarded as a veto's
  where none is —, and the method's arm commands are carried out again once the arm is back:
  the method never commanded the arm from a servoed pose (a policy trained without the servo
  drove it into the object from there).
* ``base_lookahead``: a step from which some command of the ``execution.lookahead_grid`` or the
  method's own (v, omega) reaches a base pose where the check passes (a grid command also along
  a base path that is collision free with the arm held, for the estimate and its shifts) takes,
  of those, the command that leaves the least grasp time after a full one-step servo toward
  that pose (the method's own on ties): a one-step model-based planner on top of the method.
* ``arm_guard``: the step's arm command is scaled by the largest of 1 and
  ``execution.servo_fractions`` for which the step's path — and, for an acceleration-limited
  arm (``control.arm_dynamics: accel_limited``), then the robot's coming to rest from the state
  it reaches (the arm braking; under ``control.base_dynamics: accel_limited`` the base stopping
  from its twist meanwhile) — is collision free with the object at the estimate and at each of
  its +-k sigma shifts (0, the arm held or braking now, where none is; the base command is then
  scaled as a vetoed step's, ``veto_command``, so that the base does not carry the held arm
  into the object): the arm never drives
  into the object the estimate shows, nor commits to a velocity it could not stop from before
  a grasp. (Until 2026-12-21 it guarded an accelerating arm only; an arm that stops at once
  was left alone, and pi_arm's own command then drove it into the object: 3 of 500 scenes
  of seed 777 for training seed 62 of the default.)

No rule reads the true object pose: every decision is made on the estimate the caller hands in
(:meth:`Supervisor.observe`).
"""

import dataclasses as dc
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from drake_mm.config import PLANNER_RULES, RULES, ExecutionConfig, check_rules
from drake_mm.grasp_motion import backoff_transform, standoff_configuration
from drake_mm.ik_set import IkSet, IkSetSolver
from drake_mm.se2 import compose
from drake_mm.station import Station
from drake_mm.stepped import SteppedScene
from drake_mm.timing import ELBOW, braking_cap, grasp_time, nearest_equivalent

REACH = 1.45  # base-centre distance to the object beyond which |IK| = 0 (IRM radius_max)
_NO_SOLUTIONS = np.zeros((0, 6))
_NO_SOLUTIONS.setflags(write=False)


class Servo(NamedTuple):
    """The last-step servo's step (:meth:`Supervisor.servo_command`)."""

    qdot: np.ndarray  # joint velocities (6,)
    fraction: float  # of the full step toward its target
    standoff: float  # m back along the approach of its target; 0: the grasp configuration


class Command(NamedTuple):
    """One control step's command: base twist, arm joint velocities (6,), grasp or not."""

    v: float
    omega: float
    qdot: np.ndarray
    grasp: bool


@dc.dataclass(frozen=True)
class Rules:
    """Which execution rules are on (see the module docstring)."""

    grasp_check: bool = False
    veto_guard: bool = False
    stall_grasp: bool = False
    eager_grasp: bool = False
    final_servo: bool = False
    base_lookahead: bool = False
    arm_guard: bool = False

    @classmethod
    def of(cls, names: Iterable[str]) -> "Rules":
        """The rules named (names of :data:`~drake_mm.config.RULES`).

        Raises:
            ValueError: an unknown name, or a rule without the rule it builds on.
        """
        return cls(**dict.fromkeys(check_rules(list(names)), True))

    def names(self) -> tuple[str, ...]:
        """The names of the rules that are on, in :data:`~drake_mm.config.RULES` order."""
        return tuple(r for r in RULES if getattr(self, r))

    def for_planner(self) -> "Rules":
        """The rules of these that apply to a planner's executor (grasp check, servo)."""
        return Rules.of(r for r in self.names() if r in PLANNER_RULES)


NO_RULES = Rules()


@dc.dataclass
class Decision:
    """What the rules did to one step's command (the ``info`` keys of a supervised step)."""

    grasp_vetoed: bool = False
    veto_guard: float = 1.0  # the fraction of a vetoed step's base command the guard kept
    grasp_on_stall: bool = False
    grasp_eager: bool = False
    arm_servo: float = 0.0  # the servo fraction used; 0: the method's own arm command
    servo_standoff: float = 0.0  # m back along the approach the servo headed for; 0: the grasp
    base_lookahead: bool = False
    servo_undo: bool = False  # final_servo's undo: the arm heads back to the method's
    undo_held: bool = False  # ... held instead, no path back being free
    undo_guard: float = 1.0  # the fraction of the base command the undo kept
    arm_guard: float = 1.0  # the fraction of the arm command the guard kept
    guard_base: float = 1.0  # the fraction of the base command kept where the guard held the arm

    @property
    def grasp_by_rule(self) -> bool:
        """Whether a grasp of this step was fired by a rule, not decided by the method."""
        return self.grasp_on_stall or self.grasp_eager


class Supervisor:
    """The execution rules on one stepped scene.

    Args:
        station: The station the scene is built on.
        scene: The stepped scene the commands act on (read, never stepped here).
        solver: IK-set solver of ``station``.
        rules: The rules that are on.
        config: Their numbers (default: the scenario's ``execution`` block).
        arm_joints: The joints the method moves (a servo moves only these).
    """

    def __init__(
        self,
        station: Station,
        scene: SteppedScene,
        solver: IkSetSolver,
        rules: Rules = NO_RULES,
        config: ExecutionConfig | None = None,
        arm_joints: tuple[int, ...] = (0, 1, 2, 3, 4, 5),
    ):
        self.station, self.scene, self.solver = station, scene, solver
        self.rules = rules
        self.config = config or station.scenario.execution
        self.arm_joints = tuple(arm_joints)
        arm = station.scenario.arm
        self.v_arm, self.a_arm = arm.velocity_limits(), arm.acceleration_limits()
        self.estimate = np.zeros(3)  # the latest object estimate, in the base frame
        self._stalled = False
        self._handed_arm: np.ndarray | None = None  # the method's arm, taken by the servo
        self._shifts_cache: tuple | None = None
        self._ik_memo: dict[tuple, tuple[IkSet | None, np.ndarray]] = {}
        self._nonempty_memo: dict[tuple, bool] = {}
        self._X_F_Fback = [backoff_transform(station, d) for d in self.config.servo_standoffs]

    # -- state ------------------------------------------------------------------------------
    def reset(self, estimate_B: np.ndarray) -> None:
        """A new episode, with its first object estimate (base frame)."""
        self._stalled, self._handed_arm = False, None
        self.observe(estimate_B)

    def observe(self, estimate_B: np.ndarray, moved: np.ndarray | None = None) -> None:
        """The latest object estimate (base frame) and the base's displacement (x, y, theta)
        in the step that led to it (None: no step)."""
        self.estimate = np.asarray(estimate_B, float).copy()
        if moved is not None:
            self._stalled = bool(np.hypot(moved[0], moved[1]) < self.config.stall_distance)
        self._ik_memo.clear()  # answers of the previous step
        self._nonempty_memo.clear()

    # -- the queries the rules are made of ---------------------------------------------------
    def ik_solutions(self, base_pose, object_pose) -> np.ndarray:
        """IK solutions (K, 6, read-only) at a base pose for an object pose (both planar, in
        W); the answers of one step are remembered (the rules ask for the same sets
        repeatedly)."""
        return self._ik(base_pose, object_pose)[1]

    def _ik(self, base_pose, object_pose) -> tuple[IkSet | None, np.ndarray]:
        """(the IK set, None out of the arm's reach; its solutions stacked), remembered."""
        base = np.asarray(base_pose, float)
        obj = np.asarray(object_pose, float)
        key = (*base, *obj)
        hit = self._ik_memo.get(key)
        if hit is not None:
            return hit
        ik, sols = None, _NO_SOLUTIONS
        if np.hypot(*(base[:2] - obj[:2])) <= REACH:
            ik = self.solver.compute(base, obj, reasons=False)
            sols = ik.all_solutions()
            sols.setflags(write=False)
        self._ik_memo[key] = (ik, sols)
        return ik, sols

    def estimate_and_shifts(self, sigmas: float | None = None) -> list[np.ndarray]:
        """The object estimate in W, then the estimate moved by +-``sigmas`` (default
        ``execution.sigmas``) noise standard deviations along x, y and yaw of the current base
        frame (up to 7 poses: :meth:`~drake_mm.noise.PoseNoiseModel.shifts`)."""
        sigmas = self.config.sigmas if sigmas is None else sigmas
        est, base = self.estimate, self.scene.base_pose
        key = (sigmas, *est, *base)
        if self._shifts_cache is not None and self._shifts_cache[0] == key:
            return self._shifts_cache[1]
        poses = [compose(base, est + d) for d in self.scene.noise.shifts(est, sigmas)]
        self._shifts_cache = (key, poses)
        return poses

    def grasp_is_robust(self, sigmas: float | None = None, base_pose=None) -> bool:
        """Whether the IK set at a base pose (default: where the base comes to rest if the
        robot grasps now, :meth:`~drake_mm.stepped.SteppedScene.rest_pose`: here under
        ``control.base_dynamics: instant``) is non-empty for the object estimate and for each
        of its shifts (:meth:`estimate_and_shifts`)."""
        base = self.scene.rest_pose() if base_pose is None else np.asarray(base_pose, float)
        return all(self.ik_nonempty(base, o) for o in self.estimate_and_shifts(sigmas))

    def ik_nonempty(self, base_pose, object_pose) -> bool:
        """Whether the IK set at a base pose for an object pose is non-empty (what the check
        needs: the solver stops at the first collision-free branch; answers remembered)."""
        base = np.asarray(base_pose, float)
        obj = np.asarray(object_pose, float)
        key = (*base, *obj)
        if key in self._ik_memo:
            return len(self.ik_solutions(base, obj)) > 0
        hit = self._nonempty_memo.get(key)
        if hit is None:
            hit = bool(np.hypot(*(base[:2] - obj[:2])) <= REACH) and self.solver.any_solution(
                base, obj
            )
            self._nonempty_memo[key] = hit
        return hit

    def servo_velocity(self, sols: np.ndarray) -> np.ndarray:
        """Joint velocities (6,) of the full one-step servo from the current arm toward the
        fastest of the IK solutions ``sols`` (:meth:`velocity_toward` its target)."""
        sim, st = self.scene, self.station
        target = grasp_time(sim.q_arm, sols, self.v_arm, self.a_arm, st.arm_lower, st.arm_upper)
        return self.velocity_toward(target.target)

    def velocity_toward(self, target: np.ndarray) -> np.ndarray:
        """Joint velocities (6,) that move the current arm straight toward ``target`` in one
        step, within the velocity limits (only the moved joints). An acceleration-limited arm
        (``control.arm_dynamics: accel_limited``) gets them scaled down together until every
        joint, ramping from its velocity and braking after the step, still stops short of the
        target (:func:`drake_mm.timing.braking_cap`, as the planners' executor does for its
        waypoints)."""
        sim = self.scene
        q = sim.q_arm
        j = list(self.arm_joints)
        qdot = np.zeros(6)
        qdot[j] = np.clip((target - q)[j] / sim.dt, -self.v_arm[j], self.v_arm[j])
        if sim.accel_limited:
            qdot *= braking_cap(target - q, qdot, sim.arm_velocity, self.a_arm, sim.dt)
        return qdot

    def path_collides(self, v: float, omega: float, qdot: np.ndarray, objects) -> bool:
        """Whether the step under (v, omega, qdot) from here collides at any collision substep
        with the object at any of ``objects`` (the same instants and clipping as the step)."""
        for _, pose, q in self.scene.substep_states(v, omega, qdot):
            if any(self.solver.in_collision(pose, o, q) for o in objects):
                return True
        return False

    def arm_can_stop(self, v: float, omega: float, qdot: np.ndarray, objects) -> bool:
        """Whether the step under (v, omega, qdot) from here and then the robot's coming to
        rest from the state it reaches (:meth:`~drake_mm.stepped.SteppedScene.stop_path`: the
        arm braking, and the base too under ``control.base_dynamics: accel_limited``) are
        collision free with the object at each of ``objects``."""
        sim = self.scene
        cmd, _ = sim.clamp(np.r_[v, omega, qdot])
        if self.path_collides(cmd[0], cmd[1], cmd[2:], objects):
            return False
        end = sim.base_after(cmd[0], cmd[1], sim.dt)
        _, poses, path = sim.stop_path(*sim.arm_after_step(cmd[2:]), end, cmd[:2])
        return not any(
            self.solver.in_collision(p, o, q) for p, q in zip(poses, path) for o in objects
        )

    def guard_command(self, v: float, omega: float, qdot: np.ndarray) -> tuple[np.ndarray, float]:
        """The arm guard: (qdot scaled, fraction), the largest fraction of 1 and
        ``execution.servo_fractions`` whose step is collision free and the arm can stop from
        (:meth:`arm_can_stop`; an arm that stops at once: the step's path alone), 0 where
        none; (qdot, 1.0) for a robot at rest and commanded to stay so. An arm at rest and
        commanded to stay while the base moves is checked once, as carried by the base: 0
        where that step collides (the arm is held either way; it is the base command that
        :meth:`veto_command` must scale)."""
        sim = self.scene
        qdot = np.asarray(qdot, float)
        resting = not np.any(qdot) and not np.any(sim.arm_velocity)
        if resting and not (v or omega):
            return qdot, 1.0
        objects = self.estimate_and_shifts()
        est = self.estimate
        if np.hypot(est[0], est[1]) > REACH + sim.v_max * sim.dt:
            objects = objects[:1]  # out of the arm's reach: only table, base and self matter
        fractions = [1.0] if resting else sorted({1.0, *self.config.servo_fractions}, reverse=True)
        for fraction in fractions:
            if self.arm_can_stop(v, omega, fraction * qdot, objects):
                return fraction * qdot, float(fraction)
        return np.zeros(6), 0.0

    def servo_margin(self) -> float:
        """The clearance (m) the servo's path keeps from the object at the estimate:
        k sigma_xy + k sigma_yaw rho (k = ``execution.servo_sigmas``, sigma at the estimate's
        distance, rho = ``Station.object_radius``). A point of the object moves by at most
        |dp| + rho |dyaw| when the object is moved by dp and turned by dyaw, so every object
        pose within k sigma_xy of the estimate in position *and* k sigma_yaw in yaw misses a
        path that keeps this clearance."""
        s_xy, s_yaw = self.scene.noise.sigmas(np.hypot(self.estimate[0], self.estimate[1]))
        k = self.config.servo_sigmas
        return k * s_xy + k * s_yaw * self.station.object_radius

    def servo_path_free(self, v: float, omega: float, qdot: np.ndarray) -> bool:
        """Whether the step under (v, omega, qdot) from here, at its collision substeps, is
        collision free with the object at the estimate and keeps :meth:`servo_margin` from
        it (the servo heads for the grasp, next to the object)."""
        estimate, margin = self.estimate_and_shifts()[0], self.servo_margin()
        for _, pose, q in self.scene.substep_states(v, omega, qdot):
            if self.solver.in_collision(pose, estimate, q):
                return False
            if margin > 0 and self.solver.robot_clearance(pose, estimate, q, margin) < margin:
                return False
        return True

    def servo_left(self, end_pose, objects) -> float:
        """Grasp time (s) the full one-step servo toward ``end_pose`` would leave (path
        collisions ignored), for the estimate (``objects[0]``) and the current arm."""
        st = self.station
        sols = self.ik_solutions(end_pose, objects[0])
        q_end = self.scene.q_arm + self.servo_velocity(sols) * self.scene.dt
        return grasp_time(q_end, sols, self.v_arm, self.a_arm, st.arm_lower, st.arm_upper).time

    # -- the rules ---------------------------------------------------------------------------
    def veto_command(self, v: float, omega: float) -> tuple[float, float, float]:
        """The veto guard: (v, omega) of a step with the arm held scaled by the largest
        fraction of 1 and ``execution.servo_fractions`` whose path with the arm held is
        collision free for the estimate and its shifts and, where the servo moved the arm
        (not yet back where the method left it), keeps the servo's clearance
        (:meth:`servo_path_free`), and that fraction; (0, 0, 0) where none is. Under
        ``accel_limited`` a held arm that is moving brakes, within the step and after it:
        the path is the step's and then the robot's coming to rest
        (:meth:`arm_can_stop`); where the robot is at rest at the step's end (``instant``
        dynamics) that is the step's path alone."""
        objects = self.estimate_and_shifts()
        held = np.zeros(6)
        # An arm the servo left next to the object keeps the servo's clearance on the way (a
        # path between the sampled shifts touched the object); asked of a method's own arm
        # too, it slowed mnmm-servo's pre-grasp drive-ons by 0.41 s on seed 777 for no success.
        servoed = self._handed_arm is not None
        for fraction in sorted({1.0, *self.config.servo_fractions}, reverse=True):
            f_v, f_omega = fraction * v, fraction * omega
            if self.arm_can_stop(f_v, f_omega, held, objects) and (
                not servoed or self.servo_path_free(f_v, f_omega, held)
            ):
                return f_v, f_omega, float(fraction)
        return 0.0, 0.0, 0.0

    def undo_command(
        self, v: float, omega: float, handed: np.ndarray
    ) -> tuple[float, float, np.ndarray, float, bool]:
        """The servo's undo: (v, omega, qdot, fraction, held), the arm heading back to
        ``handed`` (:meth:`velocity_toward`) and the base command scaled by the largest
        fraction of 1, ``execution.servo_fractions`` and 0 whose path is collision free for
        the estimate and its shifts and keeps the servo's clearance (:meth:`servo_path_free`);
        where none is, the arm held (``held``) and the base as :meth:`veto_command`."""
        back = self.velocity_toward(handed)
        objects = self.estimate_and_shifts()
        for fraction in (*sorted({1.0, *self.config.servo_fractions}, reverse=True), 0.0):
            f_v, f_omega = fraction * v, fraction * omega
            # The way back starts where the servo left the arm, next to the object: it keeps
            # the servo's own clearance (a path between the sampled shifts touched the object).
            if not self.path_collides(f_v, f_omega, back, objects) and self.servo_path_free(
                f_v, f_omega, back
            ):
                return f_v, f_omega, back, float(fraction), False
        v, omega, fraction = self.veto_command(v, omega)
        return v, omega, np.zeros(6), fraction, True

    def lookahead_command(self, v: float, omega: float) -> tuple[float, float] | None:
        """The one-step base lookahead: the (v, omega) to take instead of the method's, or
        None to keep the method's."""
        sim, sc = self.scene, self.station.scenario
        est = self.estimate
        if np.hypot(est[0], est[1]) > REACH + sc.base.v_max * sim.dt:
            return None
        n_v, n_w = self.config.lookahead_grid
        grid = np.array([(a, b) for a in np.linspace(-1, 1, n_v) for b in np.linspace(-1, 1, n_w)])
        # The method's own command first: it is kept on ties.
        v_c = np.r_[v, (grid[:, 0] + 1.0) / 2.0 * sc.base.v_max]
        w_c = np.r_[omega, grid[:, 1] * sc.base.omega_max]
        ends = np.array([sim.rest_pose_after(a, b) for a, b in zip(v_c, w_c)])
        objects = self.estimate_and_shifts()
        # Necessary for the check, for every command at once: an IK branch for the estimate.
        candidates = np.flatnonzero(self.solver.reachable(ends, objects[0]))
        best: tuple[float, int] | None = None
        for k in candidates:
            if not self.grasp_is_robust(base_pose=ends[k]):
                continue
            # The method's own path is checked by the step itself; a grid one with the arm held.
            if k > 0 and self.path_collides(v_c[k], w_c[k], np.zeros(6), objects):
                continue
            left = self.servo_left(ends[k], objects)
            if best is None or left < best[0] - 1e-9:
                best = (left, int(k))
        if best is None or best[1] == 0:
            return None
        return float(v_c[best[1]]), float(w_c[best[1]])

    def servo_candidates(self, ik: IkSet, sols: np.ndarray) -> list[Servo]:
        """The servo's candidate steps toward the grasp of ``ik`` (the IK set for the estimate
        where the base will stop): the fractions of the full step toward the fastest solution,
        largest first, then for every solution the one-step heading for each of its standoff
        configurations (nearest 2 pi-equivalents, the elbow not across +-pi). ``sols``:
        ``ik``'s solutions, stacked."""
        st, q = self.station, self.scene.q_arm
        full = self.servo_velocity(sols)
        out = [Servo(f * full, float(f), 0.0) for f in sorted(self.config.servo_fractions)[::-1]]
        for g, grasp in enumerate(ik.grasps):
            for q_g in grasp.solutions:
                for d, X_F_Fback in zip(self.config.servo_standoffs, self._X_F_Fback):
                    q_s = standoff_configuration(st, ik, g, q_g, X_F_Fback)
                    if q_s is None:
                        continue
                    target = nearest_equivalent(q, q_s[None], st.arm_lower, st.arm_upper)[0]
                    target[ELBOW] = q_s[ELBOW]
                    out.append(Servo(self.velocity_toward(target), 1.0, float(d)))
        return out

    def servo_command(self, v: float, omega: float) -> Servo | None:
        """The last-step arm servo, or None if the check is not predicted to pass after this
        step, or no candidate that leaves less grasp time than the arm held has a free path."""
        sim, st = self.scene, self.station
        pred = sim.rest_pose_after(v, omega)
        if not self.grasp_is_robust(base_pose=pred):
            return None
        ik, sols = self._ik(pred, self.estimate_and_shifts()[0])
        if ik is None or not len(sols):  # not after a passing check; for the type checker
            return None

        def left(qdot: np.ndarray) -> float:  # grasp time for the estimate after the step
            q_end = sim.arm_after_step(qdot)[0]
            return grasp_time(q_end, sols, self.v_arm, self.a_arm, st.arm_lower, st.arm_upper).time

        held = left(np.zeros(6))
        candidates = self.servo_candidates(ik, sols)
        times = [left(c.qdot) for c in candidates]
        for k in sorted(range(len(candidates)), key=lambda k: times[k]):  # stable: ties keep
            if times[k] > held:  # the larger fraction, the fractions before the standoffs
                break
            if self.servo_path_free(v, omega, candidates[k].qdot):
                return candidates[k]
        return None

    def supervise(self, command: Command) -> tuple[Command, Decision]:
        """One step of a policy under the rules: the command to carry out, and what the rules
        did. Call :meth:`observe` with the step's estimate after carrying it out."""
        r = self.rules
        v, omega, qdot, grasp = command
        d = Decision()
        if grasp and r.grasp_check:
            d.grasp_vetoed = not self.grasp_is_robust()
            grasp = not d.grasp_vetoed
        elif (r.eager_grasp or (r.stall_grasp and self._stalled)) and self.grasp_is_robust():
            # Robust here: the base has stopped (stall), or every further step only adds time.
            grasp = True
            d.grasp_on_stall = r.stall_grasp and self._stalled
            d.grasp_eager = not d.grasp_on_stall
        if grasp:
            return Command(v, omega, qdot, True), d
        if d.grasp_vetoed:
            # A vetoed grasp drives on with the base command (guarded) and holds the arm.
            if r.veto_guard:
                v, omega, d.veto_guard = self.veto_command(v, omega)
            return Command(v, omega, np.zeros(6), False), d
        if r.base_lookahead:
            base_command = self.lookahead_command(v, omega)
            if base_command is not None:
                (v, omega), d.base_lookahead = base_command, True
        if r.final_servo:
            handed = self._handed_arm
            # The undo's last step lands on ``handed`` to rounding (~1e-15 rad); 1e-9 is far
            # above that and far below any motion a step commands.
            if handed is not None and np.allclose(self.scene.q_arm, handed, rtol=0, atol=1e-9):
                self._handed_arm = handed = None  # back where the method left it: its arm again
            servo = self.servo_command(v, omega)
            if servo is not None:
                if handed is None:
                    self._handed_arm = self.scene.q_arm.copy()
                qdot, d.arm_servo, d.servo_standoff = servo
            elif handed is not None:
                # The servo's prediction failed: the arm heads back to the method's.
                v, omega, qdot, d.undo_guard, d.undo_held = self.undo_command(v, omega, handed)
                d.servo_undo = True
        if r.arm_guard:
            qdot, d.arm_guard = self.guard_command(v, omega, qdot)
            if d.arm_guard == 0.0 and (v or omega):
                # No fraction of the arm command is free, so the arm is held: the base must not
                # carry the held arm into the object either (guarded as a veto's drive-on).
                v, omega, d.guard_base = self.veto_command(v, omega)
        return Command(v, omega, qdot, False), d

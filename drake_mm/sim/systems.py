"""The LeafSystems of the closed-loop simulation: the motion reference the robot tracks, the
noisy object-pose sensor, the contact monitor and the control step every method runs in.

Commands are vectors of :data:`COMMAND_SIZE` numbers, ``(v, omega, qdot_1..6, grasp, stop)``:
a base twist (m/s, rad/s), six arm joint velocities (rad/s) and two flags (> 0.5 is on):
``grasp`` stops the robot and runs the grasp motion, ``stop`` stops it and ends the episode
without a grasp.
"""

import dataclasses as dc
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from drake_mm.collision import CATEGORIES, Contact, classify_contacts
from drake_mm.execution import Command
from drake_mm.grasp_motion import GraspMotion
from drake_mm.noise import PoseNoiseModel
from drake_mm.se2 import relative, wrap_angle
from drake_mm.station import Station
from drake_mm.stepped import integrate_unicycle, step_toward, stopping_path
from drake_mm.timing import joint_motion_time, motion_progress

COMMAND_SIZE = 10


def command_vector(command: Command | None) -> np.ndarray:
    """The command port value (10,) of a :class:`~drake_mm.execution.Command`; None stops."""
    if command is None:
        return np.r_[np.zeros(8), 0.0, 1.0]
    return np.r_[command.v, command.omega, command.qdot, float(command.grasp), 0.0]


# Layout of the motion reference's discrete state.
POSE, Q, V, W, QDOT = slice(0, 3), slice(3, 9), 9, 10, slice(11, 17)
MODE, T_DECIDE, T_PATH, Q_FROM, Q_TO, T_MOTION = 17, 18, 19, slice(20, 26), slice(26, 32), 32
INTENT, ACC_V, ACC_W, QDDOT, OBJECT = 33, 34, 35, slice(36, 42), slice(42, 45)
ERR_BASE, ERR_ARM, IK_COUNT = 45, 46, 47
# The grasp motion's waypoints after the current segment (two at most, row-major), their count,
# and, for a grasp without a collision-free motion, its reasons (:func:`reason_bits`).
QUEUE, N_QUEUED, BLOCKED = slice(48, 60), 60, 61
REFERENCE_SIZE = 62
#: What a blocked grasp motion reports besides contact categories (bit ``len(CATEGORIES)``).
NO_PREGRASP = "no pre-grasp configuration"
#: Modes of the reference: tracking commands, stopping (base and arm to rest), the grasp
#: motion, done (at rest, the episode is over).
DRIVE, STOPPING, GRASPING, DONE = 0, 1, 2, 3
#: Intents of a stop: a grasp motion follows, or nothing.
GRASP, STOP = 1, 2


def reason_bits(reasons: str) -> int:
    """A blocked grasp motion's reasons (``GraspMotion.collision``: categories of
    :data:`drake_mm.collision.CATEGORIES`, comma-separated, or :data:`NO_PREGRASP`) as bits."""
    bits = 0
    for r in filter(None, (r.strip() for r in reasons.split(","))):
        bits |= 1 << (CATEGORIES.index(r) if r in CATEGORIES else len(CATEGORIES))
    return bits or 1 << len(CATEGORIES)


def bits_reasons(bits: int) -> str:
    """The inverse of :func:`reason_bits`."""
    names = [*CATEGORIES, NO_PREGRASP]
    return ", ".join(n for i, n in enumerate(names) if bits >> i & 1)


def _base_step(pose: np.ndarray, v: float, omega: float, h: float) -> np.ndarray:
    """The reference base pose after one plant step ``h`` at (v, omega): the unicycle's exact
    arc, the heading kept unwrapped (the planar joint's angle)."""
    nxt = integrate_unicycle(pose, v, omega, h)
    nxt[2] = pose[2] + float(wrap_angle(nxt[2] - pose[2]))
    return nxt


def stopping_pose(
    pose: np.ndarray, twist: np.ndarray, accel_limits: np.ndarray, h: float, held_steps: int = 1
) -> np.ndarray:
    """Where the :class:`MotionReference` comes to rest after a stop decided at ``pose``
    (x, y, theta in W) while moving at ``twist`` (v, omega): the end of
    :func:`drake_mm.stepped.stopping_path` (``held_steps`` plant steps more under the held
    twist, then (v, omega) brought to zero by at most ``accel_limits * h`` per plant step of
    ``h`` s, as the reference's stopping mode does). Returns (x, y, theta) with theta
    wrapped."""
    _, poses = stopping_path(pose, twist, accel_limits, h, held_steps)
    end = np.asarray(pose, float).copy() if len(poses) == 0 else poses[-1]
    end[2] = float(wrap_angle(end[2]))
    return end


class MotionReference(LeafSystem):
    """The motion the robot's controllers track: the commanded base twist and arm joint
    velocities within the velocity *and* acceleration limits, and the grasp motion along the
    time model's path (:func:`drake_mm.timing.motion_progress`).

    Every plant step ``h`` the reference velocities move toward the (clamped) command by at
    most ``accel_max h`` (base forward), ``alpha_max h`` (turn) and ``acceleration_max h`` (each
    joint); the reference pose integrates them (the unicycle's exact arc over ``h``, the arm
    linearly within its joint limits). A grasp or stop command brings every velocity to zero
    the same way; a grasp then runs the grasp motion for the true object pose at the base pose
    where the robot stopped, segment by segment from rest to rest (the stepped scene's grasp
    motion, :class:`drake_mm.grasp_motion.GraspMotionPlanner`: its waypoints and times); a
    grasp without a collision-free motion ends the episode at rest (``BLOCKED``).

    Input ports: ``command`` (10, see the module docstring), ``state`` (the plant's state).
    Output ports: ``desired_state`` (the plant's q and v), ``desired_acceleration`` (the
    plant's vdot), ``reference`` (the discrete state, :data:`REFERENCE_SIZE`).

    Args:
        station: The simulated station (its plant's position and velocity order).
        grasp_motion: ``(base_pose, object_pose, q_arm) -> (|IK|, GraspMotion)``: the IK set's
            size for the object at the base pose and the grasp motion from ``q_arm``.
    """

    def __init__(
        self,
        station: Station,
        grasp_motion: Callable[[Any, Any, Any], tuple[int, GraspMotion]],
    ):
        super().__init__()
        sc = station.scenario
        self._station = station
        self._grasp_motion = grasp_motion
        self._h = float(station.plant.time_step())
        self._nq, self._nv = station.plant.num_positions(), station.plant.num_velocities()
        self._base_q, self._arm_q, self._obj_q = station.base_q, station.arm_q, station.object_q
        self._v_lim = np.array([sc.base.v_max, sc.base.omega_max])
        self._a_lim = np.array([sc.base.accel_max, sc.base.alpha_max])
        self._qdot_lim = sc.arm.velocity_limits()
        self._qddot_lim = sc.arm.acceleration_limits()
        self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self.DeclareVectorInputPort("state", self._nq + self._nv)
        self._xd = self.DeclareDiscreteState(REFERENCE_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        ticket = {self.xd_ticket()}
        self.DeclareVectorOutputPort(
            "desired_state", self._nq + self._nv, self._desired_state, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "desired_acceleration", self._nv, self._desired_accel, prerequisites_of_calc=ticket
        )
        self.DeclareStateOutputPort("reference", self._xd)

    def initial_state(self, base_pose, q_arm, object_pose) -> np.ndarray:
        """The reference at rest at an initial condition, shape (:data:`REFERENCE_SIZE`,)."""
        x = np.zeros(REFERENCE_SIZE)
        x[POSE], x[Q], x[OBJECT] = base_pose, q_arm, object_pose
        return x

    # -- outputs -----------------------------------------------------------------------------
    def _desired_state(self, context: Context, output: BasicVector) -> None:
        x = context.get_discrete_state(self._xd).get_value()
        th, v, w = x[POSE][2], x[V], x[W]
        q = np.zeros(self._nq)
        q[self._base_q], q[self._arm_q], q[self._obj_q] = x[POSE], x[Q], x[OBJECT]
        vel = np.zeros(self._nv)  # the planar joints' velocities are (xdot, ydot, thetadot) in W
        vel[self._base_q] = v * np.cos(th), v * np.sin(th), w
        vel[self._arm_q] = x[QDOT]
        output.SetFromVector(np.r_[q, vel])

    def _desired_accel(self, context: Context, output: BasicVector) -> None:
        x = context.get_discrete_state(self._xd).get_value()
        th, v, w, a = x[POSE][2], x[V], x[W], x[ACC_V]
        acc = np.zeros(self._nv)
        c, s = np.cos(th), np.sin(th)
        acc[self._base_q] = a * c - v * w * s, a * s + v * w * c, x[ACC_W]
        acc[self._arm_q] = x[QDDOT]
        output.SetFromVector(acc)

    # -- the update --------------------------------------------------------------------------
    def _update(self, context: Context, discrete_state) -> None:
        h = self._h
        x = context.get_discrete_state(self._xd).get_value().copy()
        cmd = self.get_input_port(0).Eval(context)
        state = self.get_input_port(1).Eval(context)
        q_meas = state[: self._nq]
        base_meas, arm_meas = q_meas[self._base_q], q_meas[self._arm_q]
        # Tracking errors against the reference at this instant (before it moves on).
        x[ERR_BASE] = max(x[ERR_BASE], float(np.hypot(*(base_meas[:2] - x[POSE][:2]))))
        x[ERR_ARM] = max(x[ERR_ARM], float(np.abs(arm_meas - x[Q]).max()))
        mode, t = int(x[MODE]), context.get_time()
        if mode == DRIVE and (cmd[8] > 0.5 or cmd[9] > 0.5):
            mode, x[INTENT], x[T_DECIDE] = STOPPING, GRASP if cmd[8] > 0.5 else STOP, t
        if mode in (DRIVE, STOPPING):
            if mode == DRIVE:
                base_target = np.clip(cmd[:2], -self._v_lim, self._v_lim)
                arm_target = np.clip(cmd[2:8], -self._qdot_lim, self._qdot_lim)
            else:
                base_target, arm_target = np.zeros(2), np.zeros(6)
            old_base, old_arm = np.array([x[V], x[W]]), x[QDOT].copy()
            base_vel = step_toward(old_base, base_target, self._a_lim * h)
            arm_vel = step_toward(old_arm, arm_target, self._qddot_lim * h)
            nxt = _base_step(x[POSE], base_vel[0], base_vel[1], h)
            q = x[Q] + arm_vel * h
            st = self._station
            at_limit = (q < st.arm_lower) | (q > st.arm_upper)
            arm_vel[at_limit] = 0.0
            x[POSE], x[Q] = nxt, np.clip(q, st.arm_lower, st.arm_upper)
            x[ACC_V], x[ACC_W] = (base_vel - old_base) / h
            x[QDDOT] = (arm_vel - old_arm) / h
            x[V], x[W], x[QDOT] = base_vel[0], base_vel[1], arm_vel
            at_rest = not np.any(base_vel) and not np.any(arm_vel)
            if mode == STOPPING and at_rest:
                mode = self._start_grasp(x, base_meas, t) if x[INTENT] == GRASP else DONE
        elif mode == GRASPING:
            x[ACC_V] = x[ACC_W] = 0.0  # at rest: no braking left over from stopping
            s = motion_progress(
                x[Q_FROM], x[Q_TO], t + h - x[T_PATH], self._qdot_lim, self._qddot_lim
            )
            q = x[Q_FROM] + float(s) * (x[Q_TO] - x[Q_FROM])
            qdot = (q - x[Q]) / h
            x[QDDOT], x[QDOT], x[Q] = (qdot - x[QDOT]) / h, qdot, q
            if t + h >= x[T_PATH] + x[T_MOTION]:
                x[Q], x[QDOT], x[QDDOT] = x[Q_TO], 0.0, 0.0
                mode = self._next_segment(x)
        else:
            x[ACC_V] = x[ACC_W] = 0.0
            x[QDDOT] = 0.0
        x[MODE] = mode
        discrete_state.set_value(self._xd, x)

    def _start_grasp(self, x: np.ndarray, base_pose: np.ndarray, t: float) -> int:
        """Plans the grasp motion from the reference arm at rest (returns the next mode)."""
        count, motion = self._grasp_motion(base_pose, x[OBJECT], x[Q])
        x[IK_COUNT] = count
        if not count:
            return DONE
        if not motion.ok:
            x[BLOCKED] = reason_bits(motion.collision)
            return DONE
        rest = motion.waypoints[1:]
        x[Q_FROM], x[Q_TO], x[T_PATH], x[T_MOTION] = (
            x[Q],
            motion.waypoints[0],
            t,
            motion.durations[0],
        )
        x[N_QUEUED] = len(rest)
        x[QUEUE] = np.r_[rest.ravel(), np.zeros(12 - rest.size)]
        return GRASPING

    def _next_segment(self, x: np.ndarray) -> int:
        """At the end of a grasp-motion segment: starts the next queued one (from rest, at the
        segment's nominal end) and returns GRASPING, or DONE after the last."""
        if x[N_QUEUED] < 1:
            return DONE
        queue = x[QUEUE].reshape(2, 6)
        x[T_PATH] += x[T_MOTION]
        x[Q_FROM], x[Q_TO] = x[Q_TO], queue[0]
        x[T_MOTION] = float(joint_motion_time(x[Q_FROM], x[Q_TO], self._qdot_lim, self._qddot_lim))
        x[QUEUE] = np.r_[queue[1], np.zeros(6)]
        x[N_QUEUED] -= 1
        return GRASPING


class TrackingLaw(LeafSystem):
    """The acceleration the inverse dynamics realises: the reference's plus a critically
    damped PD on the tracking error, vdot = vdot_d + w^2 (q_d - q) + 2 w (v_d - v) (the law of
    Drake's ``InverseDynamicsController``, which needs an actuator on every joint; the
    planar joints have none).

    Input ports ``state``, ``desired_state`` (the plant's q and v), ``desired_acceleration``;
    output port ``acceleration`` (the plant's vdot).
    """

    def __init__(self, station: Station, bandwidth: float):
        super().__init__()
        self._nq = station.plant.num_positions()
        nv = station.plant.num_velocities()
        self._kp, self._kd = bandwidth**2, 2.0 * bandwidth
        self.DeclareVectorInputPort("state", self._nq + nv)
        self.DeclareVectorInputPort("desired_state", self._nq + nv)
        self.DeclareVectorInputPort("desired_acceleration", nv)
        self.DeclareVectorOutputPort("acceleration", nv, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        x = self.get_input_port(0).Eval(context)
        x_d = self.get_input_port(1).Eval(context)
        a_d = self.get_input_port(2).Eval(context)
        n = self._nq
        output.SetFromVector(a_d + self._kp * (x_d[:n] - x[:n]) + self._kd * (x_d[n:] - x[n:]))


class PoseSensor(LeafSystem):
    """The robot's estimate of the object pose: every control period, a fresh draw of the
    noise model (:class:`~drake_mm.noise.PoseNoiseModel`) around the true object pose in the
    base frame, held until the next one (zero-order hold, as a camera pipeline at the control
    rate). The generator lives in the Context (abstract state), set per episode with
    :meth:`set_generator` (the scene's own: the stepped scene's draws).

    Input port ``state`` (the plant's); output port ``estimate`` (x, y, yaw) in B (m, rad).
    """

    def __init__(self, station: Station, noise: PoseNoiseModel, period: float):
        super().__init__()
        self._noise = noise
        self._base_q, self._obj_q = station.base_q, station.object_q
        n = station.plant.num_positions() + station.plant.num_velocities()
        self.DeclareVectorInputPort("state", n)
        self._rng = self.DeclareAbstractState(AbstractValue.Make(np.random.default_rng(0)))
        self._xd = self.DeclareDiscreteState(3)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("estimate", self._xd)

    def set_generator(self, context: Context, rng: np.random.Generator) -> None:
        """The generator of this episode's draws (in this system's ``context``)."""
        context.get_mutable_abstract_state(self._rng).set_value(rng)

    def _update(self, context: Context, state: State) -> None:
        q = self.get_input_port(0).Eval(context)
        pose_BO = relative(q[self._base_q], q[self._obj_q])
        rng = state.get_mutable_abstract_state(self._rng).get_value()
        state.get_mutable_discrete_state(self._xd).SetFromVector(self._noise.observe(pose_BO, rng))


class ContactMonitor(LeafSystem):
    """Checks the scene for penetrating pairs every ``period`` and keeps the first colliding
    instant and its classified contacts (the stepped scene's categories,
    :func:`drake_mm.collision.classify_contacts`).

    Input port ``query`` (SceneGraph's query object). Read the result with :meth:`contacts`
    and :meth:`collision_time`.
    """

    def __init__(self, station: Station, period: float):
        super().__init__()
        self._station = station
        self.DeclareAbstractInputPort("query", AbstractValue.Make(QueryObject()))
        self._time = self.DeclareDiscreteState([np.inf])
        self._contacts = self.DeclareAbstractState(AbstractValue.Make(()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def _update(self, context: Context, state: State) -> None:
        if np.isfinite(context.get_discrete_state(self._time).get_value()[0]):
            return  # the first collision is kept
        query = self.get_input_port(0).Eval(context)
        if query.HasCollisions():
            state.get_mutable_discrete_state(self._time).SetFromVector([context.get_time()])
            found = tuple(classify_contacts(self._station, query))
            state.get_mutable_abstract_state(self._contacts).set_value(found)

    def collision_time(self, context: Context) -> float | None:
        """Time (s) of the first colliding check, or None."""
        t = float(context.get_discrete_state(self._time).get_value()[0])
        return t if np.isfinite(t) else None

    def contacts(self, context: Context) -> tuple[Contact, ...]:
        """The classified contacts of the first colliding check (empty if none)."""
        return context.get_abstract_state(self._contacts).get_value()


class Decider(Protocol):
    """A method's decision rule, one call per control step (a policy, a planner's executor).

    What changes during an episode lives in its ``memory`` (kept in the Context by
    :class:`ControlStep`); the decider itself holds only what does not change (weights,
    solvers, models it writes scratch values into).
    """

    def initial_memory(self) -> Any:
        """The memory at the start of an episode (copyable: the Context clones it)."""
        ...

    def decide(
        self, memory: Any, estimate_B: np.ndarray, base_pose: np.ndarray, q_arm: np.ndarray
    ) -> tuple[Any, Command | None]:
        """The next memory and the command of this step (None: stop, no grasp), given the
        latest object estimate in the base frame (x, y, yaw), the measured base pose
        (x, y, theta) in W and the six measured arm angles (rad)."""
        ...

    def outcome(self, memory: Any) -> dict:
        """The episode's row fields the method knows: ``replans``, ``plan_compute_s``,
        ``failure`` (why it stopped without a grasp, '' otherwise), ``grasp_by``."""
        ...


@dc.dataclass
class StepMemory:
    """:class:`ControlStep`'s part of the memory: steps taken, the sample instant of the
    decision that ended the episode, the method's own memory."""

    steps: int = 0
    decided_at: float | None = None
    method: Any = None


class ControlStep(LeafSystem):
    """A method as a controller: at every control step (period ``dt``, one plant step ``h``
    after the sensor's sample, so it sees the fresh estimate), the decider turns the estimate
    and the measured state into a command, held until the next step.

    Input ports ``estimate`` (3) and ``state`` (the plant's); output port ``command``
    (:data:`COMMAND_SIZE`).
    """

    def __init__(self, decider: Decider, station: Station, dt: float):
        super().__init__()
        self.decider = decider
        self._h = float(station.plant.time_step())
        self._base_q, self._arm_q = station.base_q, station.arm_q
        n = station.plant.num_positions() + station.plant.num_velocities()
        self.DeclareVectorInputPort("estimate", 3)
        self.DeclareVectorInputPort("state", n)
        self._memory = self.DeclareAbstractState(AbstractValue.Make(StepMemory()))
        self._xd = self.DeclareDiscreteState(COMMAND_SIZE)
        self.DeclarePeriodicUnrestrictedUpdateEvent(dt, self._h, self._update)
        self.DeclareStateOutputPort("command", self._xd)

    def reset(self, context: Context) -> None:
        """A new episode (in this system's ``context``): the decider's initial memory, no
        command."""
        memory = StepMemory(method=self.decider.initial_memory())
        context.get_mutable_abstract_state(self._memory).set_value(memory)
        context.get_mutable_discrete_state(self._xd).SetZero()

    def memory(self, context: Context) -> StepMemory:
        return context.get_abstract_state(self._memory).get_value()

    def _measured(self, context: Context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The estimate (3,), the base pose (3,, theta wrapped) and the arm (6,) now."""
        estimate = self.get_input_port(0).Eval(context)
        q = self.get_input_port(1).Eval(context)
        base = q[self._base_q].copy()
        base[2] = float(wrap_angle(base[2]))
        return estimate.copy(), base, q[self._arm_q].copy()

    def _decide(self, context: Context, memory: Any) -> tuple[Any, Command | None]:
        return self.decider.decide(memory, *self._measured(context))

    def _update(self, context: Context, state: State) -> None:
        memory: StepMemory = state.get_mutable_abstract_state(self._memory).get_value()
        if memory.decided_at is not None:
            return  # the episode's last decision is taken
        memory.method, command = self._decide(context, memory.method)
        if command is None or command.grasp:
            memory.decided_at = context.get_time() - self._h
        else:
            memory.steps += 1
        state.get_mutable_discrete_state(self._xd).SetFromVector(command_vector(command))


class ActionDecider(Protocol):
    """A decision rule that turns an action from outside the Diagram (a learner's, through
    :class:`ActionStep`'s ``action`` port) into a command, and the measured state into the
    learner's observation."""

    action_size: int
    observation_size: int

    def initial_memory(self) -> Any: ...

    def decide(
        self,
        memory: Any,
        action: np.ndarray,
        estimate_B: np.ndarray,
        base_pose: np.ndarray,
        q_arm: np.ndarray,
    ) -> tuple[Any, Command | None]:
        """As :meth:`Decider.decide`, with the action held on the ``action`` port."""
        ...

    def observe(self, estimate_B: np.ndarray, base_pose: np.ndarray, q_arm: np.ndarray):
        """The observation (``observation_size``,) of the estimate and the measured state."""
        ...

    def outcome(self, memory: Any) -> dict: ...


class ActionStep(ControlStep):
    """A :class:`ControlStep` whose decider acts on an ``action`` input port (size
    ``decider.action_size``; sampled at each control step) and which publishes the decider's
    ``observation`` (an output port computed from the estimate and the measured state): the
    ports a :class:`pydrake.gym.DrakeGymEnv` drives."""

    def __init__(self, decider: ActionDecider, station: Station, dt: float):
        super().__init__(decider, station, dt)  # type: ignore[arg-type]
        self.DeclareVectorInputPort("action", decider.action_size)
        self.DeclareVectorOutputPort("observation", decider.observation_size, self._observation)

    def _decide(self, context: Context, memory: Any) -> tuple[Any, Command | None]:
        action = self.GetInputPort("action").Eval(context).copy()
        return self.decider.decide(memory, action, *self._measured(context))  # type: ignore[call-arg]

    def _observation(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.decider.observe(*self._measured(context)))  # type: ignore[attr-defined]

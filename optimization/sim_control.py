"""The planners with their executor as controllers of the simulation (:mod:`drake_mm.sim`):
one :class:`PlannerDecider` per planner method (``pbp``, ``mdi``, ``mni``, ``mnmm`` and the
``-servo`` methods), registered through entry points (``pyproject.toml``, group
``drake_mm.controllers``).

The decider is the stepped executor (:mod:`optimization.executor`) turned into a state machine
of one decision per control step, on the sensor's estimate and the measured state: it plans
with the method's own planner and :class:`~optimization.planners.PlanningContext`, drives the
planned path one step per decision through the executor's safety filter, pre-grasp arm motion
and (``-servo``) last-step servo (:meth:`~optimization.executor.Executor.path_step`, the same
code the stepped executor runs), and on arrival re-checks the IK set for the fresh estimate
(:meth:`~optimization.executor.Executor.grasp_here`, with the execution rules of a ``-servo``
method), re-plans from there up to ``planners.max_replans`` times, then grasps. The executor
acts on a model :class:`~drake_mm.stepped.SteppedScene` whose state the decider sets to the
measured one every step (never stepped).

What the dynamics change, and how the decider meets it:

* The base does not stop the instant a step ends: a decision taken while it moves at the last
  commanded (v, omega) is carried out once the reference has braked within ``base.accel_max``
  and ``base.alpha_max``. The arrival check therefore judges the base pose where the robot
  comes to rest (:func:`drake_mm.sim.systems.stopping_pose`), not the pose measured mid-brake,
  with the estimate re-expressed in that frame; a re-plan after a failed check starts where
  the base is, with its twist (it drives on into the new path), as the stepped executor's.
* The arm reaches a commanded joint velocity only within ``arm.acceleration_max``
  (0.25 rad/s^2: 2 s to full speed, longer than a 1.5 s step), so the executor's velocity
  command toward a pre-grasp waypoint, made for an arm that stops the instant a step ends,
  overshoots the waypoint by up to v^2 / (2 a) (0.5 rad at full speed: into the table or the
  object it was to pre-grasp). The decider passes the acceleration limits and the arm's
  velocity (the reference's ramp, predicted from its own commands) to
  :meth:`~optimization.executor.Executor.arm_command`, which scales the synchronised command
  down until every joint can still stop at the waypoint after the step. While the base drives
  the arm keeps closing in on its waypoints (within :data:`DRIVING_REACH`: MNMM's pre-grasp
  configuration keeps only ``planners.mnmm_min_distance`` from the table, so a few
  hundredths of a radian matter); once the base has arrived, a waypoint counts as reached
  within :func:`arm_reach_tolerance` per joint (the distance a joint covers rest to rest in
  one control step, a dt^2 / 4: what is left costs the grasp motion no more than the control
  step another waypoint step would).
"""

import dataclasses as dc

import numpy as np

from drake_mm.execution import Command
from drake_mm.methods import MethodContext, get_method
from drake_mm.se2 import compose, relative
from drake_mm.sim.controllers import ControllerSpec
from drake_mm.sim.systems import stopping_pose
from drake_mm.stepped import SteppedScene, ramp_velocity
from optimization.executor import DRIVING_REACH, Executor, arm_reach_tolerance
from optimization.methods import PlannerMethod
from optimization.planners.base import Plan

NO_BASE_POSE = "no valid base pose"
BUDGET = "step budget exhausted"


@dc.dataclass
class PlannerMemory:
    """What changes in a planner's episode (kept in the Context by the ControlStep).

    Attributes:
        started: The first plan was made.
        commands: The current plan's path, (v, omega) per control step before the filter.
        k: Index of the next of ``commands``.
        waypoints: Pre-grasp arm waypoints not reached yet, each (6,).
        last_u: The (v, omega) the last decision commanded (the base's twist now).
        arm_vel: The arm's joint velocities (rad/s, (6,)) at the end of the last step, as the
            reference ramps them toward each command within ``arm.acceleration_max``.
        replans, plan_compute_s, servo_steps, steps: As the stepped executor counts them.
        failure: Why the episode stopped without a grasp ('' while none).
        plans: The plans made, in order.
    """

    started: bool = False
    commands: list[np.ndarray] = dc.field(default_factory=list)
    k: int = 0
    waypoints: list[np.ndarray] = dc.field(default_factory=list)
    last_u: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    arm_vel: np.ndarray = dc.field(default_factory=lambda: np.zeros(6))
    replans: int = 0
    plan_compute_s: float = 0.0
    servo_steps: int = 0
    steps: int = 0
    failure: str = ""
    plans: list[Plan] = dc.field(default_factory=list)


class PlannerDecider:
    """A :class:`~drake_mm.sim.systems.Decider` of a planner method (see the module docstring).

    Args:
        method: The planner method as built for the stepped scene (its planner, planning
            context, replan flag and execution rules are used).
    """

    def __init__(self, method: PlannerMethod):
        planning = method.planning
        station = planning.ctx.station
        sc = station.scenario
        self.planner = method.planner
        self.model = SteppedScene(station, planning.scene.noise)
        self.executor = Executor(
            planning.ctx, self.model, method.executor.replan, method.executor.rules
        )
        self.accel_limits = np.array([sc.base.accel_max, sc.base.alpha_max])
        self.h = float(sc.sim.time_step)
        self.reached = arm_reach_tolerance(sc)
        self.arm_accel = sc.arm.acceleration_limits()
        self.arm_vmax = sc.arm.velocity_limits()

    def initial_memory(self) -> PlannerMemory:
        return PlannerMemory()

    def decide(self, memory: PlannerMemory, estimate_B, base_pose, q_arm):
        m, model = memory, self.model
        model.base_pose = np.asarray(base_pose, float).copy()
        model.q_arm = np.asarray(q_arm, float).copy()
        model.arm_velocity = m.arm_vel.copy()  # what the model's rules predict from
        model.base_twist = m.last_u.copy()  # the same, under base_dynamics accel_limited
        estimate_B = np.asarray(estimate_B, float)
        if not m.started:
            m.started = True
            estimate = compose(model.base_pose, estimate_B)
            return self._start(m, self.planner.plan(model.base_pose.copy(), estimate), estimate)
        return self._next(m, estimate_B)

    def _start(self, m: PlannerMemory, plan: Plan | None, estimate: np.ndarray):
        """A new plan from the model's state (``estimate`` in W): its first step."""
        if plan is None:
            m.failure = NO_BASE_POSE
            return m, None
        ex = self.executor
        plan.object_estimate = estimate.copy()
        m.plans.append(plan)
        m.plan_compute_s += plan.compute_s
        q = self.model.q_arm
        m.waypoints = [] if plan.q_pregrasp is None else ex.pregrasp_motion(q, plan.q_pregrasp)
        m.commands, m.k = ex.path_commands(plan), 0
        return self._next(m, relative(self.model.base_pose, estimate))

    def _next(self, m: PlannerMemory, estimate_B: np.ndarray):
        """The decision of a step: drive the path, finish the arm, or check and grasp."""
        ex, model = self.executor, self.model
        if m.k < len(m.commands):
            if m.steps >= ex.max_steps:
                m.failure = BUDGET
                return m, None
            last = m.k == len(m.commands) - 1
            u, qdot, servoed = ex.path_step(
                m.commands[m.k],
                last,
                estimate_B,
                m.waypoints,
                DRIVING_REACH,
                self.arm_accel,
                m.arm_vel,
            )
            m.k += 1
            m.servo_steps += servoed
            return self._drive(m, u, qdot)
        if m.waypoints and m.steps < ex.max_steps:
            qdot = ex.arm_command(model.q_arm, m.waypoints, self.reached, self.arm_accel, m.arm_vel)
            if m.waypoints:
                return self._drive(m, np.zeros(2), qdot)
        if not ex.replan:
            return self._grasp(m)
        # Arrival: the check where the base comes to rest, on the fresh estimate.
        estimate = compose(model.base_pose, estimate_B)
        measured, twist = model.base_pose.copy(), model.base_twist.copy()
        model.base_pose = stopping_pose(measured, m.last_u, self.accel_limits, self.h)
        model.base_twist = np.zeros(2)  # the check is made where the base is at rest
        at_rest_B = relative(model.base_pose, estimate)
        if ex.grasp_here(at_rest_B, estimate):
            return self._grasp(m)
        if m.replans >= ex.max_replans:
            if ex.rules.grasp_check:  # never grasps where the check fails
                m.failure = f"grasp check failed after {m.replans} re-plans"
                return m, None
            return self._grasp(m)
        m.replans += 1
        # A re-plan starts where the base is, still moving, as the stepped executor's does:
        # the new path's first command ramps from the twist it has (not from the rest pose
        # it would have braked to, which it never does: it drives on).
        model.base_pose, model.base_twist = measured, twist
        return self._start(m, self.planner.plan(measured.copy(), estimate), estimate)

    def _drive(self, m: PlannerMemory, u: np.ndarray, qdot: np.ndarray):
        m.steps += 1
        m.last_u = np.asarray(u, float).copy()
        qdot = np.clip(qdot, -self.arm_vmax, self.arm_vmax)
        m.arm_vel = ramp_velocity(m.arm_vel, qdot, self.arm_vmax, self.arm_accel, self.model.dt)
        return m, Command(float(u[0]), float(u[1]), np.asarray(qdot, float).copy(), False)

    def _grasp(self, m: PlannerMemory):
        return m, Command(0.0, 0.0, np.zeros(6), True)

    def outcome(self, memory: PlannerMemory) -> dict:
        return {
            "failure": memory.failure,
            "replans": memory.replans,
            "plan_compute_s": memory.plan_compute_s,
            "grasp_by": "planner",
        }


def build_planner_decider(name: str, mc: MethodContext) -> PlannerDecider:
    """The decider of the registered planner method ``name``.

    Raises:
        TypeError: ``name`` is registered but is not a planner method.
    """
    method = get_method(name).build(mc)
    if not isinstance(method, PlannerMethod):
        raise TypeError(f"method {name!r} is not a planner method")
    return PlannerDecider(method)


def _spec(name: str) -> ControllerSpec:
    return ControllerSpec(name, lambda mc: build_planner_decider(name, mc))


PBP = _spec("pbp")
MDI = _spec("mdi")
MNI = _spec("mni")
MNMM = _spec("mnmm")
MNMM_SERVO = _spec("mnmm-servo")
PBP_SERVO = _spec("pbp-servo")
MNI_SERVO = _spec("mni-servo")

"""Runs a planning baseline in the stepped scene, with noisy estimates and re-planning.

One episode: observe (noisy) -> plan from the start pose and the estimate -> drive the planned
path step by step (through the osqp safety filter; MNMM's arm moves to its pre-grasp
configuration meanwhile) -> on arrival observe again and check the IK set for the fresh
estimate -> re-plan from where the robot stands, up to ``planners.max_replans`` times -> grasp.
The grasp succeeds when the IK set for the *true* object pose at the final base pose is
non-empty, nothing collided and the grasp motion from the arm configuration at the grasp
decision is found (:mod:`drake_mm.grasp_motion`: by default the synchronised minimum-time
straight motion to the fastest IK solution; with ``grasp_motion.path: pregrasp`` the fastest
collision-free one); its time is that motion's.

With execution rules (:mod:`drake_mm.execution`; the ``-servo`` methods), the planner gets the
tools the hybrid ``ours`` has where they apply to a plan: ``grasp_check`` commits the grasp on
arrival only if the IK set is non-empty for the fresh estimate *and* its +-k sigma shifts
(else it re-plans), and ``final_servo`` replaces the arm command of the last step of each
planned path by the supervisor's servo toward the fastest IK solution for the latest estimate
at the pose that step reaches (the same fractions and collision check as ``ours``; the
pre-grasp motion is then given up); ``arm_guard`` scales every arm command down until its step
is collision free and the arm could still brake to rest (an acceleration-limited arm), and
where no fraction is — or the base would carry an arm at rest into something — scales the
base command as for ``ours``. Rules a planner has no use for (eager and stall grasp, the base
lookahead: the plan chooses its own base motion and grasp instant) are not applied.
"""

import dataclasses as dc

import numpy as np

from drake_mm.collision import CollisionChecker
from drake_mm.config import Scenario
from drake_mm.execution import NO_RULES, Rules, Supervisor
from drake_mm.grasp_motion import GraspMotionPlanner
from drake_mm.scenes import Scene
from drake_mm.se2 import compose
from drake_mm.stepped import SteppedScene
from drake_mm.timing import braking_cap, nearest_equivalent
from optimization.arm_motion import plan_arm_motion, segment_collision_free
from optimization.navigation import SafetyFilter
from optimization.planners.base import Plan, Planner, PlanningContext

NO_TRUE_IK = "no IK solution for the true object pose"


@dc.dataclass
class Episode:
    """Outcome of one executed episode (times in s)."""

    method: str
    scene: int
    success: bool
    failure: str
    nav_time: float
    manip_time: float
    replans: int
    steps: int
    plan_compute_s: float
    final_base_pose: np.ndarray
    ik_true: int
    path: np.ndarray = dc.field(repr=False, default_factory=lambda: np.zeros((0, 3)))
    plans: list[Plan] = dc.field(repr=False, default_factory=list)
    arm_path: np.ndarray = dc.field(repr=False, default_factory=lambda: np.zeros((0, 6)))
    grasped: bool = False
    servo_steps: int = 0  # plan paths whose last step servoed the arm (``final_servo``)
    grasp_estimate: np.ndarray | None = None  # the object estimate (W) the grasp was decided on

    @property
    def total_time(self) -> float:
        return self.nav_time + self.manip_time

    def row(self) -> dict:
        return {
            "method": self.method,
            "scene": self.scene,
            "success": int(self.success),
            "failure": self.failure,
            "nav_time": self.nav_time,
            "manip_time": self.manip_time,
            "total_time": self.total_time,
            "replans": self.replans,
            "steps": self.steps,
            "plan_compute_s": self.plan_compute_s,
            "ik_true": self.ik_true,
            "final_x": self.final_base_pose[0],
            "final_y": self.final_base_pose[1],
            "final_theta": self.final_base_pose[2],
            "grasp_by": "planner" if self.grasped else "",
        }


#: rad per joint: a pre-grasp waypoint counts as reached while the base still drives (under an
#: acceleration-limited arm; an arm that stops at once reaches it exactly).
DRIVING_REACH = 1e-3


def arm_reach_tolerance(scenario: Scenario) -> np.ndarray:
    """Per joint (6,), rad: the distance a joint covers from rest to rest in one control step
    at its acceleration limit, a_j dt^2 / 4 (an acceleration-limited arm's pre-grasp waypoint
    tolerance once the base has arrived)."""
    return scenario.arm.acceleration_limits() * scenario.control.dt**2 / 4.0


class Executor:
    """Executes planners in a stepped scene.

    Args:
        ctx: Planning context (station, IRM, IK-set solver).
        scene: The stepped scene to drive (must be built on ``ctx.station``).
        replan: Re-check and re-plan on arrival (None: the scenario's ``planners.replan``).
        rules: Execution rules (only :data:`~drake_mm.config.PLANNER_RULES` apply; see the
            module docstring).
    """

    def __init__(
        self,
        ctx: PlanningContext,
        scene: SteppedScene,
        replan: bool | None = None,
        rules: Rules = NO_RULES,
    ):
        self.ctx = ctx
        self.scene = scene
        sc = ctx.station.scenario
        self.replan = sc.planners.replan if replan is None else replan
        self.max_replans = sc.planners.max_replans
        self.max_steps = sc.planners.max_steps
        self.filter = SafetyFilter(ctx.station)
        self._checker = CollisionChecker(ctx.station)
        self.rules = rules.for_planner()
        self.supervisor = Supervisor(ctx.station, scene, ctx.solver, self.rules)
        self.grasp_motion = GraspMotionPlanner(ctx.station, ctx.solver)
        self.arrived_reach = arm_reach_tolerance(sc)

    def _ramp(self, reached) -> tuple:
        """(reached, accel, velocity) for :meth:`arm_command` in the stepped scene: under
        ``control.arm_dynamics: accel_limited`` the arm's acceleration limits and velocity and
        the tolerance ``reached`` (the simulator's), else an arm that stops at once."""
        if not self.scene.accel_limited:
            return 1e-9, None, None
        accel = self.ctx.station.scenario.arm.acceleration_limits()
        return reached, accel, self.scene.arm_velocity.copy()

    def arm_command(
        self,
        q: np.ndarray,
        waypoints: list[np.ndarray],
        reached: float | np.ndarray = 1e-9,
        accel: np.ndarray | None = None,
        velocity: np.ndarray | None = None,
    ) -> np.ndarray:
        """Synchronised joint velocities toward the first unreached waypoint (drops the
        waypoints within ``reached`` rad of ``q``, per joint, from the list).

        With ``accel`` (rad/s^2, (6,)): an arm that reaches a commanded velocity only within
        its acceleration limits, moving at ``velocity`` (rad/s, (6,); default at rest), as in
        the simulator. The velocities are then scaled down together (the joint path stays
        straight) until every joint, ramping to its command within the step and braking
        after it, still stops at the waypoint (:func:`braking_cap`). Without (the stepped
        scene: velocities change instantly) nothing is scaled.
        """
        while waypoints and np.all(np.abs(waypoints[0] - q) <= reached):
            waypoints.pop(0)
        if not waypoints:
            return np.zeros(6)
        target = waypoints[0]
        vmax = self.ctx.station.scenario.arm.velocity_limits()
        dt = self.scene.dt
        # Straight line in joint space, synchronised so that all joints arrive together.
        delta = target - q
        steps_needed = np.ceil((np.abs(delta) / vmax).max() / dt - 1e-9)
        if steps_needed <= 0:
            return np.zeros(6)
        qdot = delta / (steps_needed * dt)
        if accel is not None:
            v0 = np.zeros(6) if velocity is None else np.asarray(velocity, float)
            qdot = qdot * braking_cap(delta, qdot, v0, np.asarray(accel, float), dt)
        return qdot

    def pregrasp_motion(self, q: np.ndarray, q_pregrasp: np.ndarray) -> list[np.ndarray]:
        """Waypoints to the pre-grasp configuration: straight to its nearest 2 pi-equivalent
        when that segment is free of self/base collisions (an elbow turned the other way round
        folds the forearm into the upper arm), else to the wrapped configuration as planned."""
        st = self.ctx.station
        near = nearest_equivalent(q, q_pregrasp, st.arm_lower, st.arm_upper)
        if np.any(near != q_pregrasp) and segment_collision_free(self._checker, st, q, near):
            return [near]
        return plan_arm_motion(st, q, np.asarray(q_pregrasp, float), self._checker)

    def path_commands(self, plan: Plan) -> list[np.ndarray]:
        """The (v, omega) of each control step of a plan's path (before the safety filter)."""
        sc = self.ctx.station.scenario
        return list(plan.path.commands(sc.base.v_max, sc.base.omega_max, self.scene.dt))

    def path_step(
        self,
        cmd: np.ndarray,
        last: bool,
        obs: np.ndarray,
        waypoints: list[np.ndarray],
        reached: float | np.ndarray = 1e-9,
        accel: np.ndarray | None = None,
        velocity: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """One step of a planned path from the scene's current state: the base command
        ``cmd`` (v, omega) through the safety filter, the arm toward its pre-grasp
        ``waypoints`` (consumed as reached), and on the ``last`` step, under ``final_servo``,
        the supervisor's servo toward the grasp for the latest estimate ``obs`` (base frame;
        the pre-grasp motion is then given up). ``reached``, ``accel`` and
        ``velocity``: as :meth:`arm_command`; the arm command then under ``arm_guard``
        (:meth:`guarded`). Returns (u (2,), qdot (6,), servoed)."""
        sim = self.scene
        u, _ = self.filter.filter(sim.base_pose, cmd)
        qdot = self.arm_command(sim.q_arm, waypoints, reached, accel, velocity)
        servoed = False
        if self.rules.final_servo and last:
            self.supervisor.observe(obs)  # the latest estimate
            servo = self.supervisor.servo_command(u[0], u[1])
            if servo is not None:
                waypoints.clear()  # the arm heads for the grasp itself
                qdot, servoed = servo[0], True
        u, qdot = self.guarded(u, qdot, obs)
        return u, qdot, servoed

    def guarded(
        self, u: np.ndarray, qdot: np.ndarray, obs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(u, qdot) under ``arm_guard`` (the supervisor's, for the latest estimate ``obs``),
        else as given: the arm command scaled to the largest free fraction, and where none is
        free — the arm held, or an arm at rest that the base would carry into something — the
        base command scaled as ``ours``'s is (``Supervisor.veto_command``)."""
        if not self.rules.arm_guard:
            return u, qdot
        sup = self.supervisor
        sup.observe(obs)
        qdot, fraction = sup.guard_command(u[0], u[1], qdot)
        if fraction == 0.0 and np.any(u):
            u = np.array(sup.veto_command(u[0], u[1])[:2])
        return u, qdot

    def grasp_here(self, obs: np.ndarray, estimate: np.ndarray) -> bool:
        """The arrival check: commit the grasp here (True) or re-plan. Without rules: the IK
        set for the fresh estimate is non-empty where the base comes to rest
        (:meth:`~drake_mm.stepped.SteppedScene.rest_pose`: here under ``control.base_dynamics:
        instant``); with ``grasp_check``: also for its shifts."""
        if self.rules.grasp_check:
            self.supervisor.observe(obs)
            return self.supervisor.grasp_is_robust()
        rest = self.scene.rest_pose()  # where it grasps: here, or where the base comes to rest
        return self.ctx.solver.compute(rest, estimate, reasons=False).count > 0

    def run(self, planner: Planner, scene: Scene, method: str | None = None) -> Episode:
        """One episode of ``planner`` on ``scene`` (``method``: the name the row carries,
        default the planner's)."""
        sim = self.scene
        obs = sim.reset(scene)
        estimate = compose(sim.base_pose, obs)
        poses, arm = [sim.base_pose.copy()], [sim.q_arm.copy()]
        plans: list[Plan] = []
        replans, compute, failure, servo_steps = 0, 0.0, "", 0
        plan = planner.plan(sim.base_pose.copy(), estimate)
        while True:
            if plan is None:
                failure = "no valid base pose"
                break
            plan.object_estimate = estimate.copy()
            plans.append(plan)
            compute += plan.compute_s
            waypoints = (
                [] if plan.q_pregrasp is None else self.pregrasp_motion(sim.q_arm, plan.q_pregrasp)
            )
            commands = self.path_commands(plan)
            for k, cmd in enumerate(commands):
                if sim.steps >= self.max_steps:
                    failure = "step budget exhausted"
                    break
                u, qdot, servoed = self.path_step(
                    cmd, k == len(commands) - 1, obs, waypoints, *self._ramp(DRIVING_REACH)
                )
                servo_steps += servoed
                r = sim.step(u[0], u[1], qdot)
                obs = r.observation
                poses.append(r.base_pose.copy())
                arm.append(r.q_arm.copy())
                if r.collided:
                    failure = "collision: " + ", ".join(sorted(r.categories()))
                    break
            if failure:
                break
            # Finish the pre-grasp arm motion if the base arrived first.
            while waypoints and sim.steps < self.max_steps:
                qdot = self.arm_command(sim.q_arm, waypoints, *self._ramp(self.arrived_reach))
                if not waypoints:
                    break
                _, qdot = self.guarded(np.zeros(2), qdot, obs)
                if not np.any(qdot) and not np.any(sim.arm_velocity):
                    break  # the guard stops the pre-grasp motion here: on to the grasp
                r = sim.step(0.0, 0.0, qdot)
                obs = r.observation
                arm.append(r.q_arm.copy())
                poses.append(r.base_pose.copy())
                if r.collided:
                    failure = "collision: " + ", ".join(sorted(r.categories()))
                    break
            if failure or not self.replan:
                break
            obs = sim.observe()
            estimate = compose(sim.base_pose, obs)
            if self.grasp_here(obs, estimate):
                break
            if replans >= self.max_replans:
                if self.rules.grasp_check:  # never grasps where the check fails
                    failure = f"grasp check failed after {replans} re-plans"
                break
            replans += 1
            plan = planner.plan(sim.base_pose.copy(), estimate)

        manip, brake_time = float("nan"), 0.0
        if not failure:
            # Under accel_limited arm / base dynamics the robot first comes to rest (a no-op
            # under instant); the grasp is planned where it stopped.
            brake_time, contacts = sim.brake()
            if contacts:
                cats = sorted({c.category for c in contacts})
                failure = "collision: braking: " + ", ".join(cats)
        true_ik = self.ctx.solver.compute(sim.base_pose, sim.object_pose, reasons=False)
        success = not failure and true_ik.count > 0
        if not failure and true_ik.count == 0:
            failure = NO_TRUE_IK
        grasped = not failure or failure == NO_TRUE_IK or failure.startswith("collision: braking")
        if success:
            motion = self.grasp_motion.plan(sim.base_pose, sim.object_pose, sim.q_arm, true_ik)
            if motion.ok:
                manip = brake_time + motion.time
            else:  # grasp_motion.path pregrasp: no collision-free grasp motion
                success, failure = False, f"collision: grasp motion: {motion.collision}"
        return Episode(
            method or planner.name,
            scene.index,
            success,
            failure,
            sim.time,
            manip,
            replans,
            sim.steps,
            compute,
            sim.base_pose.copy(),
            true_ik.count,
            np.array(poses),
            plans,
            np.array(arm),
            grasped=grasped,
            servo_steps=servo_steps,
            grasp_estimate=estimate.copy() if grasped else None,
        )

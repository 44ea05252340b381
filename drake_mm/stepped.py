"""The stepped scene: the station's Drake Diagram advanced one control step at a time.

Planners and the gymnasium environment both step this object; nothing else simulates the world.
A step applies a command (v, omega, six arm joint velocities) for ``control.dt`` seconds:

* the commands are clamped to the limits (|v| <= v_max, |omega| <= omega_max,
  |qdot| <= arm.velocity_max) and the arm to its joint limits;
* the unicycle is integrated exactly (arc of radius v/omega); the arm linearly under
  ``control.arm_dynamics: instant`` (the default: each step's joint velocities apply at once
  and the arm stops the instant the step ends), or under ``accel_limited`` (as the simulator's
  arm) with each joint velocity ramping from the last step's toward the command within
  ``arm.acceleration_max`` and carried over to the next step; a joint reaching its limit stops;
* SceneGraph is queried at ``control.collision_substeps`` evenly spaced instants of the step; at
  the first colliding instant the robot stops there and the step reports the classified contacts
  (base-table, arm-table, arm-base, arm-self, arm-object);
* the observation is the object pose in the base frame with distance-proportional noise.

Before a grasp motion the robot must be at rest: :meth:`SteppedScene.brake` brings every joint
to rest within its acceleration limit and, under ``control.base_dynamics: accel_limited``
(where (v, omega) also ramp between commands), the base from its last twist (a no-op under
``instant``), checking the path for collisions; the methods count its time as manipulation
and grasp where the robot stopped (the simulator does the same).
"""

import dataclasses as dc
from collections.abc import Iterator

import numpy as np

from drake_mm.collision import CollisionChecker, Contact
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import Scene
from drake_mm.se2 import relative, wrap_angle
from drake_mm.station import Station


def integrate_unicycle(pose: np.ndarray, v: float, omega: float, t: float) -> np.ndarray:
    """Exact pose (x, y, theta) after driving at constant (v, omega) for t seconds."""
    x, y, th = (float(c) for c in pose)
    if abs(omega) < 1e-12:
        return np.array([x + v * t * np.cos(th), y + v * t * np.sin(th), float(wrap_angle(th))])
    th1 = th + omega * t
    r = v / omega
    return np.array(
        [
            x + r * (np.sin(th1) - np.sin(th)),
            y - r * (np.cos(th1) - np.cos(th)),
            float(wrap_angle(th1)),
        ]
    )


def step_toward(value: np.ndarray, target: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``value`` moved toward ``target`` by at most ``step`` (per component)."""
    return value + np.clip(target - value, -step, step)


def ramped_unicycle(pose, twist0, twist, accel, t: float, h: float) -> np.ndarray:
    """Pose (x, y, theta) ``t`` s after ``pose`` of a base moving at ``twist0`` (v, omega) and
    commanded ``twist``: each of v and omega moves toward its command by at most ``accel * h``
    (m/s^2, rad/s^2; (2,)) per plant step of ``h`` s, the pose advanced plant step by plant
    step at the new twist (the simulator's reference), and once both have arrived along the
    exact arc. The whole step at ``twist`` when it equals ``twist0``."""
    vel = np.asarray(twist0, float).copy()
    twist = np.asarray(twist, float)
    pose = np.asarray(pose, float).copy()
    step = np.asarray(accel, float) * h
    elapsed = 0.0
    while np.any(vel != twist) and elapsed + h <= t + 1e-12:
        vel = step_toward(vel, twist, step)
        arrived = np.abs(twist - vel) <= 1e-12  # rounding would keep it one ulp short
        vel[arrived] = twist[arrived]
        pose = integrate_unicycle(pose, vel[0], vel[1], h)
        elapsed += h
    if t > elapsed:
        pose = integrate_unicycle(pose, vel[0], vel[1], t - elapsed)
    return pose


def stopping_path(
    pose, twist, accel, h: float, held_steps: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """The base poses of a stop decided at ``pose`` (x, y, theta in W) while moving at
    ``twist`` (v, omega), plant step by plant step of ``h`` s: ``held_steps`` steps more under
    the held twist (the simulator's reference sees a new command one plant step after the
    control step decides it), then (v, omega) brought to zero by at most ``accel * h`` (m/s^2,
    rad/s^2; (2,)) per step. Returns (times (n,), poses (n, 3), theta wrapped); empty at rest."""
    pose = np.asarray(pose, float).copy()
    vel = np.asarray(twist, float).copy()
    if not np.any(vel):
        return np.zeros(0), np.zeros((0, 3))
    times, poses = [], []
    step = np.asarray(accel, float) * h
    k = 0
    while np.any(vel) or k < held_steps:
        if k >= held_steps:
            vel = step_toward(vel, np.zeros(2), step)
        pose = integrate_unicycle(pose, vel[0], vel[1], h)
        k += 1
        times.append(k * h)
        poses.append(pose.copy())
    return np.array(times), np.array(poses)


def ramp_velocity(v0, command, v_max, a_max, dt: float) -> np.ndarray:
    """Joint velocities after one control step of ``dt`` s of an acceleration-limited arm
    (``control.arm_dynamics: accel_limited``, the simulator's reference): from ``v0`` toward
    ``command`` clamped to +-``v_max``, by at most ``a_max * dt`` (all (6,))."""
    v0 = np.asarray(v0, float)
    target = np.clip(np.asarray(command, float), -v_max, v_max)
    ramp = np.asarray(a_max, float) * dt
    return v0 + np.clip(target - v0, -ramp, ramp)


@dc.dataclass
class StepResult:
    """Outcome of one control step.

    Attributes:
        base_pose: Base pose (x, y, theta) in W after the step.
        q_arm: Arm configuration (rad) after the step.
        command: The command actually applied after clamping, (v, omega, qdot_1..6).
        clamped: Whether any command component was clamped.
        contacts: Classified contacts at the first colliding instant (empty if none).
        collision_time: Time into the step (s) of that instant, or None.
        observation: Noisy object pose (x, y, yaw) in the base frame after the step.
        time: Episode time (s) after the step.
    """

    base_pose: np.ndarray
    q_arm: np.ndarray
    command: np.ndarray
    clamped: bool
    contacts: list[Contact]
    collision_time: float | None
    observation: np.ndarray
    time: float

    @property
    def collided(self) -> bool:
        return bool(self.contacts)

    def categories(self) -> set[str]:
        return {c.category for c in self.contacts}


class SteppedScene:
    """Robot, table and object in the station's Diagram, advanced by :meth:`step`.

    Args:
        station: The station (its Diagram, plant and SceneGraph are used).
        noise: Pose-noise model of the observation; None uses the scenario's noise block.
    """

    def __init__(self, station: Station, noise: PoseNoiseModel | None = None):
        self.station = station
        sc = station.scenario
        self.noise = noise if noise is not None else PoseNoiseModel.from_config(sc.noise)
        self.dt = sc.control.dt
        self.substeps = sc.control.collision_substeps
        self.v_max, self.omega_max = sc.base.v_max, sc.base.omega_max
        self.qdot_max = sc.arm.velocity_limits()  # (6,)
        self.qddot_max = sc.arm.acceleration_limits()  # (6,)
        self.accel_limited = sc.control.arm_dynamics == "accel_limited"
        self.base_accel_limited = sc.control.base_dynamics == "accel_limited"
        self.base_accel = np.array([sc.base.accel_max, sc.base.alpha_max])
        self.plant_step = sc.sim.time_step  # the simulator's, for the base's ramps and stops
        self.brake_resolution = sc.grasp_motion.resolution
        self.checker = CollisionChecker(station)
        self.context = self.checker.context
        self._rng = np.random.default_rng(0)
        self.base_pose = np.zeros(3)
        self.q_arm = np.asarray(sc.arm.tucked, dtype=float).copy()
        self.arm_velocity = np.zeros(6)  # carried between steps under accel_limited only
        self.base_twist = np.zeros(2)  # (v, omega), carried under base_dynamics accel_limited
        self.object_pose = np.zeros(3)
        self.time = 0.0
        self.steps = 0

    # -- state -------------------------------------------------------------------------------
    def reset(
        self,
        scene: Scene | None = None,
        *,
        base_pose=None,
        object_pose=None,
        q_arm=None,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Puts the robot and object at an initial condition and returns the first observation.

        Args:
            scene: A sampled scene (its base pose, object pose and noise seed); the keyword
                arguments override its fields.
            base_pose: Start pose (x, y, theta) of B in W.
            object_pose: (x, y, yaw) of the object on the table top.
            q_arm: Start arm configuration; default the scenario's tucked configuration.
            rng: Generator of the observation noise; default the scene's own.

        Raises:
            ValueError: non-finite values, an object off the table, or a start in collision.
        """
        st = self.station
        if scene is not None:
            base_pose = scene.base_pose if base_pose is None else base_pose
            object_pose = scene.object_pose if object_pose is None else object_pose
            rng = scene.rng() if rng is None else rng
        base_pose = np.zeros(3) if base_pose is None else np.asarray(base_pose, float)
        object_pose = np.zeros(3) if object_pose is None else np.asarray(object_pose, float)
        q_arm = np.asarray(st.scenario.arm.tucked if q_arm is None else q_arm, float)
        for name, v, n in (
            ("base_pose", base_pose, 3),
            ("object_pose", object_pose, 3),
            ("q_arm", q_arm, 6),
        ):
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be {n} finite numbers, got {v.tolist()}")
        # The object's footprint (its half-diagonal) must stay on the table top.
        if np.hypot(object_pose[0], object_pose[1]) + 0.05 / np.sqrt(2) > st.table_radius:
            raise ValueError(
                f"object off the table: ({object_pose[0]:.3f}, "
                f"{object_pose[1]:.3f}) is beyond the table radius "
                f"{st.table_radius} m"
            )
        if np.any(q_arm < st.arm_lower) or np.any(q_arm > st.arm_upper):
            raise ValueError(f"q_arm outside the joint limits: {q_arm.tolist()}")
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.base_pose, self.object_pose, self.q_arm = base_pose, object_pose, q_arm.copy()
        self.arm_velocity, self.base_twist = np.zeros(6), np.zeros(2)
        self.time, self.steps = 0.0, 0
        self._write()
        contacts = self.checker.contacts() if self.checker.in_collision() else []
        if contacts:
            raise ValueError(
                "start configuration in collision: " + "; ".join(str(c) for c in contacts)
            )
        return self.observe()

    def _write(self, base_pose=None, q_arm=None) -> None:
        st = self.station
        q = st.full_q(
            self.base_pose if base_pose is None else base_pose,
            self.q_arm if q_arm is None else q_arm,
            self.object_pose,
        )
        self.checker.set_positions(q)

    # -- observation -------------------------------------------------------------------------
    def true_object_in_base(self) -> np.ndarray:
        """True planar pose (x, y, yaw) of the object frame in the base frame."""
        return relative(self.base_pose, self.object_pose)

    def observe(self) -> np.ndarray:
        """A fresh noisy observation of the object pose in the base frame."""
        return self.noise.observe(self.true_object_in_base(), self._rng)

    # -- stepping ----------------------------------------------------------------------------
    def clamp(self, command: np.ndarray) -> tuple[np.ndarray, bool]:
        """Command (v, omega, qdot_1..6) clamped to the limits, and whether anything changed."""
        c = np.asarray(command, dtype=float)
        lim = np.r_[self.v_max, self.omega_max, self.qdot_max]
        out = np.clip(c, -lim, lim)
        return out, bool(np.any(out != c))

    def arm_after(self, qdot: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q, qdot) of the arm ``t`` s into a step commanded ``qdot`` from the current state,
        unclamped and before the joint limits: linear under ``instant``; under
        ``accel_limited`` each joint's velocity ramps from :attr:`arm_velocity` toward its
        command at its acceleration limit, then holds."""
        qdot = np.asarray(qdot, float)
        if not self.accel_limited:
            return self.q_arm + qdot * t, qdot.copy()
        v0, a = self.arm_velocity, self.qddot_max
        ramp = np.minimum(t, np.abs(qdot - v0) / a)  # time spent accelerating, per joint
        acc = np.sign(qdot - v0) * a
        q = self.q_arm + v0 * ramp + 0.5 * acc * ramp**2 + qdot * (t - ramp)
        return q, v0 + acc * ramp

    def base_after(self, v: float, omega: float, t: float, pose=None, twist=None) -> np.ndarray:
        """Base pose ``t`` s into a step commanded (v, omega) from ``pose`` moving at ``twist``
        (default: the current pose and :attr:`base_twist`), unclamped: the exact arc under
        ``control.base_dynamics: instant``; under ``accel_limited`` (v, omega) ramp from the
        twist toward the command first (:func:`ramped_unicycle`)."""
        pose = self.base_pose if pose is None else pose
        if not self.base_accel_limited:
            return integrate_unicycle(pose, v, omega, t)
        twist = self.base_twist if twist is None else twist
        return ramped_unicycle(pose, twist, (v, omega), self.base_accel, t, self.plant_step)

    def rest_pose(self, pose=None, twist=None) -> np.ndarray:
        """Where the base comes to rest if the robot stops for a grasp at ``pose`` moving at
        ``twist`` (default: now; :func:`stopping_path`): ``pose`` itself under
        ``base_dynamics: instant``."""
        pose = self.base_pose if pose is None else np.asarray(pose, float)
        if not self.base_accel_limited:
            return pose.copy()
        twist = self.base_twist if twist is None else twist
        _, poses = stopping_path(pose, twist, self.base_accel, self.plant_step)
        return pose.copy() if len(poses) == 0 else poses[-1]

    def rest_pose_after(self, v: float, omega: float) -> np.ndarray:
        """:meth:`rest_pose` at the end of a step commanded (v, omega) from now (unclamped)."""
        end = self.base_after(v, omega, self.dt)
        return self.rest_pose(end, (v, omega)) if self.base_accel_limited else end

    def substep_states(
        self, v: float, omega: float, qdot: np.ndarray
    ) -> Iterator[tuple[float, np.ndarray, np.ndarray]]:
        """(t, base pose, arm) at each collision substep of one control step from the current
        state under (v, omega, qdot), unclamped: the instants, the exact unicycle, the arm's
        motion (:meth:`arm_after`) and the joint clipping that :meth:`step` checks (the
        execution rules check planned steps with it)."""
        st = self.station
        for k in range(1, self.substeps + 1):
            t = self.dt * k / self.substeps
            pose = self.base_after(v, omega, t)
            q, _ = self.arm_after(qdot, t)
            yield t, pose, np.clip(q, st.arm_lower, st.arm_upper)

    def braking_path(self, q=None, velocity=None) -> tuple[np.ndarray, np.ndarray]:
        """The arm's braking path to rest, every joint at its acceleration limit, from ``q``
        moving at ``velocity`` (default: the current arm and :attr:`arm_velocity`):
        (times (n,), configurations (n, 6)), sampled every ``grasp_motion.resolution`` rad of
        the largest joint travel after the start (which is not included), clipped to the joint
        limits. Empty at rest (always under ``instant``: the arm is already still)."""
        q0 = self.q_arm if q is None else np.asarray(q, float)
        v0 = self.arm_velocity if velocity is None else np.asarray(velocity, float)
        duration = float((np.abs(v0) / self.qddot_max).max())
        if duration <= 0.0:
            return np.zeros(0), np.zeros((0, 6))
        travel = float(np.abs(self._braked(q0, v0, np.array([duration]))[0] - q0).max())
        n = max(2, int(np.ceil(travel / self.brake_resolution)) + 1)
        times = np.linspace(0.0, duration, n)[1:]
        return times, self._braked(q0, v0, times)

    def _braked(self, q0: np.ndarray, v0: np.ndarray, times: np.ndarray) -> np.ndarray:
        """The braking arm's configurations (n, 6) at ``times`` (n,) after the start."""
        a, st = self.qddot_max, self.station
        tt = np.minimum(np.asarray(times, float)[:, None], np.abs(v0) / a)
        q = q0 + v0 * tt - 0.5 * np.sign(v0) * a * tt**2
        return np.clip(q, st.arm_lower, st.arm_upper)

    def arm_after_step(self, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, qdot) of the arm at the end of a collision-free step commanded ``qdot``
        (clamped as :meth:`step` clamps): the joint limits applied, a joint at its limit
        stopped; the velocity carried over under ``accel_limited``, zero under ``instant``."""
        qdot = np.clip(np.asarray(qdot, float), -self.qdot_max, self.qdot_max)
        q_free, velocity = self.arm_after(qdot, self.dt)
        lo, hi = self.station.arm_lower, self.station.arm_upper
        q = np.clip(q_free, lo, hi)
        if not self.accel_limited:
            return q, np.zeros(6)
        return q, np.where((q_free < lo) | (q_free > hi), 0.0, velocity)

    def stop_path(
        self, q=None, velocity=None, pose=None, twist=None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The robot coming to rest for a grasp from arm ``q`` moving at ``velocity`` and the
        base at ``pose`` moving at ``twist`` (defaults: the current state): the arm along
        :meth:`braking_path`, the base along :func:`stopping_path` (``base_dynamics:
        accel_limited``; at once otherwise), both from the same instant. Returns (times (n,),
        base poses (n, 3), arm configurations (n, 6)) at the arm's braking samples and the base's
        plant steps; empty where both are at rest."""
        q0 = self.q_arm if q is None else np.asarray(q, float)
        pose = self.base_pose if pose is None else np.asarray(pose, float)
        arm_t, arm_q = self.braking_path(q0, velocity)  # arm_q: at rest in (0, 6) too
        base_t, base_p = np.zeros(0), np.zeros((0, 3))
        if self.base_accel_limited:
            twist = self.base_twist if twist is None else twist
            base_t, base_p = stopping_path(pose, twist, self.base_accel, self.plant_step)
        if len(base_t) == 0:
            return arm_t, np.tile(pose, (len(arm_t), 1)), arm_q
        times = np.union1d(arm_t, base_t)
        k = np.searchsorted(base_t, times, side="right") - 1  # the last base sample at or before
        poses = np.where((k >= 0)[:, None], base_p[np.maximum(k, 0)], pose)
        v0 = self.arm_velocity if velocity is None else np.asarray(velocity, float)
        return times, poses, self._braked(q0, v0, times)

    def brake(self) -> tuple[float, list[Contact]]:
        """Brings the robot to rest for a grasp along :meth:`stop_path` (as the simulator's
        robot before a grasp motion), checking each of its states for collisions. Returns
        (stopping time in s, contacts at the first colliding state, where the robot then
        stays). Under ``instant`` arm and base (or at rest) it is already still: (0.0, [])."""
        times, poses, path = self.stop_path()
        if len(times) == 0:
            return 0.0, []
        duration, contacts = float(times[-1]), []
        pose, q = self.base_pose, self.q_arm
        for t, pose, q in zip(times, poses, path):
            self._write(base_pose=pose, q_arm=q)
            if self.checker.in_collision():
                contacts = self.checker.contacts()
                duration = float(t)
                break
        self.base_pose, self.q_arm = pose.copy(), q.copy()
        self.arm_velocity, self.base_twist = np.zeros(6), np.zeros(2)
        self._write()
        return duration, contacts

    def step(self, v: float, omega: float, qdot_arm=None) -> StepResult:
        """Advances one control step of ``dt`` under (v, omega, qdot_arm).

        Args:
            v: Forward speed (m/s).
            omega: Turn rate (rad/s).
            qdot_arm: Six arm joint velocities (rad/s); None keeps the arm still.

        Raises:
            ValueError: a non-finite or wrongly shaped command.
        """
        qdot = np.zeros(6) if qdot_arm is None else np.asarray(qdot_arm, dtype=float)
        raw = np.r_[float(v), float(omega), qdot.ravel()]
        if raw.shape != (8,):
            raise ValueError(f"qdot_arm must have 6 entries, got {qdot.size}")
        if not np.all(np.isfinite(raw)):
            raise ValueError(f"command contains NaN or inf: {raw.tolist()}")
        cmd, clamped = self.clamp(raw)
        contacts: list[Contact] = []
        collision_time = None
        pose, q = self.base_pose, self.q_arm
        for t, pose, q in self.substep_states(cmd[0], cmd[1], cmd[2:]):
            self._write(pose, q)
            if self.checker.in_collision():
                contacts = self.checker.contacts()
                collision_time = t
                break
        if collision_time is None:
            self.arm_velocity = self.arm_after_step(cmd[2:])[1]
            self.base_twist = cmd[:2].copy() if self.base_accel_limited else np.zeros(2)
        else:  # stopped by a collision
            self.arm_velocity, self.base_twist = np.zeros(6), np.zeros(2)
        self.base_pose, self.q_arm = pose, q
        self.time += self.dt if collision_time is None else collision_time
        self.steps += 1
        return StepResult(
            pose.copy(), q.copy(), cmd, clamped, contacts, collision_time, self.observe(), self.time
        )

    def publish(self) -> None:
        """Sends the current state to the station's visualizers (Meshcat), at the episode time."""
        self._write()
        self.context.SetTime(self.time)
        self.station.diagram.ForcedPublish(self.context)

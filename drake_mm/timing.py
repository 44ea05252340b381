"""Time models: synchronised minimum-time joint motion and base navigation time.

Joint motion: the arm moves along the straight line in joint space from q to the target, every
joint under its own |qdot_j| <= v_j and |qddot_j| <= a_j (limits are scalars or six values),
synchronised so that all joints start and stop together. Along the line q(s) = q + s d the
limits become ds/dt <= min_j v_j / |d_j| and d2s/dt2 <= min_j a_j / |d_j|, and the duration is
that of a trapezoidal (or triangular) profile of s over [0, 1] — exactly what Drake's Toppra
computes for the same path (checked in the tests). With one v/a ratio on every joint this is
the time of the joint with the largest travel (relative to its limits).

Grasp targets: IK solutions are reported wrapped to (-pi, pi], but the UR5e joints turn +-2 pi,
so the same physical configuration is also reached at q_j + 2 pi k. The manipulation time to a
solution is taken to its nearest 2 pi-equivalent within the joint limits, joint by joint
(:func:`nearest_equivalent`; the collision status of equivalents is identical).
"""

import dataclasses as dc

import numpy as np

from drake_mm.se2 import wrap_angle

TWO_PI = 2.0 * np.pi
UR_LIMIT = TWO_PI  # UR5e joint range +-2 pi


def joint_limits(value, name: str = "limit", n: int = 6) -> np.ndarray:
    """A per-joint limit vector (n,) from a scalar or n values; raises ValueError unless every
    entry is finite and positive."""
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(
            f"{name} must be one positive number or {n}, got {np.asarray(value).tolist()}"
        )
    return v


def single_joint_time(distance: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """Minimum time (s) to travel ``distance`` (rad, any shape) from rest to rest.

    Trapezoid when the joint reaches v_max (|D| >= v^2/a): T = |D|/v + v/a; otherwise a
    triangle: T = 2 sqrt(|D|/a).
    """
    D = np.abs(np.asarray(distance, dtype=float))
    return np.where(D >= v_max**2 / a_max, D / v_max + v_max / a_max, 2.0 * np.sqrt(D / a_max))


def joint_motion_time(q_from: np.ndarray, q_to: np.ndarray, v_max=0.5, a_max=0.25) -> np.ndarray:
    """Synchronised minimum-time duration (s) of a joint-space straight-line motion.

    Args:
        q_from: Start configuration(s), shape (..., n).
        q_to: Goal configuration(s), broadcastable to q_from.
        v_max: Joint speed limit(s) (rad/s): a scalar or one per joint, shape (n,).
        a_max: Joint acceleration limit(s) (rad/s^2): a scalar or one per joint, shape (n,).

    Returns:
        Durations, shape (...).
    """
    d = np.abs(np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float))
    n = d.shape[-1]
    v = joint_limits(v_max, "v_max", n)
    a = joint_limits(a_max, "a_max", n)
    # Path-parameter limits: ds/dt <= 1 / tv and d2s/dt2 <= 1 / ta over s in [0, 1].
    tv = (d / v).max(axis=-1)  # (...) time at full speed of the limiting joint
    ta = (d / a).max(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        trapezoid = tv + np.where(tv > 0, ta / np.where(tv > 0, tv, 1.0), 0.0)
    return np.where(ta <= tv**2, trapezoid, 2.0 * np.sqrt(ta))


def motion_progress(q_from, q_to, t, v_max=0.5, a_max=0.25) -> np.ndarray:
    """Path parameter s(t) in [0, 1] of the synchronised straight-line motion of
    :func:`joint_motion_time` (the configuration is q_from + s (q_to - q_from)), at times t (s).

    The parameter accelerates at 1 / ta, cruises at 1 / tv and decelerates symmetrically
    (a triangle when it never reaches the cruise rate), which keeps every joint within its
    limits and arrives at ``joint_motion_time``.
    """
    d = np.abs(np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float))
    n = d.shape[-1]
    tv = float((d / joint_limits(v_max, "v_max", n)).max())
    ta = float((d / joint_limits(a_max, "a_max", n)).max())
    t = np.asarray(t, dtype=float)
    if tv == 0.0:
        return np.ones_like(t)
    T = float(joint_motion_time(q_from, q_to, v_max, a_max))
    tc = min(ta / tv, T / 2.0)  # end of the acceleration phase
    a = 1.0 / ta
    tt = np.clip(t, 0.0, T)
    up = 0.5 * a * tt**2
    cruise = 0.5 * a * tc**2 + a * tc * (tt - tc)
    down = 1.0 - 0.5 * a * (T - tt) ** 2
    s = np.where(tt < tc, up, np.where(tt <= T - tc, cruise, down))
    return np.clip(s, 0.0, 1.0)


def nearest_equivalent(
    q_from: np.ndarray, q_to: np.ndarray, lower=-UR_LIMIT, upper=UR_LIMIT
) -> np.ndarray:
    """The 2 pi-equivalent of ``q_to`` nearest to ``q_from``, joint by joint, within limits.

    Args:
        q_from: Reference configuration(s), shape (..., n).
        q_to: Target configuration(s) (e.g. wrapped IK solutions), broadcastable, within limits.
        lower, upper: Joint limits (rad), scalars or shape (n,).

    Returns:
        Targets, shape of the broadcast; every joint is q_to + 2 pi k for the integer k that
        brings it nearest to q_from while staying inside [lower, upper].
    """
    q0 = np.asarray(q_from, dtype=float)
    q1 = np.asarray(q_to, dtype=float)
    q0, q1 = np.broadcast_arrays(q0, q1)
    ks = np.arange(-2, 3, dtype=float)  # |q| <= 2 pi limits allow at most two equivalents
    cand = q1[..., None] + TWO_PI * ks  # (..., n, 5)
    lo = np.asarray(lower, dtype=float)[..., None] - 1e-9
    hi = np.asarray(upper, dtype=float)[..., None] + 1e-9
    ok = (cand >= lo) & (cand <= hi)
    ok |= ks == 0  # the given value itself is always allowed
    dist = np.where(ok, np.abs(cand - q0[..., None]), np.inf)
    k = np.argmin(dist, axis=-1)
    return np.take_along_axis(cand, k[..., None], axis=-1)[..., 0]


@dc.dataclass(frozen=True)
class GraspChoice:
    """The fastest grasp motion: its duration (s), the index of the IK solution and the joint
    target actually driven to (the solution's nearest 2 pi-equivalent, shape (6,))."""

    time: float
    index: int
    target: np.ndarray


def grasp_time(
    q_from: np.ndarray,
    solutions: np.ndarray,
    v_max=0.5,
    a_max=0.25,
    lower=-UR_LIMIT,
    upper=UR_LIMIT,
) -> GraspChoice:
    """Manipulation time to the fastest IK solution, over the solutions' 2 pi-equivalents.

    Args:
        q_from: Arm configuration at the grasp decision, shape (6,).
        solutions: IK solutions, shape (K, 6), K >= 1.
        v_max, a_max: Joint limits (scalars or (6,)), as in :func:`joint_motion_time`.
        lower, upper: Joint position limits (rad).

    Returns:
        The :class:`GraspChoice`.
    """
    sols = np.asarray(solutions, dtype=float).reshape(-1, 6)
    if len(sols) == 0:
        raise ValueError("grasp_time needs at least one IK solution")
    targets = nearest_equivalent(q_from, sols, lower, upper)  # (K, 6)
    t = joint_motion_time(q_from, targets, v_max, a_max)
    k = int(np.argmin(t))
    return GraspChoice(float(t[k]), k, targets[k])


ELBOW = 2  # the elbow cannot pass +-pi: the forearm folds into the upper arm (self-collision)


def gap_to_solutions(
    q: np.ndarray,
    solutions: np.ndarray,
    joints,
    lower=-UR_LIMIT,
    upper=UR_LIMIT,
    wrapped_only=(ELBOW,),
):
    """min over solutions of the infinity-norm joint gap |e - q| on ``joints`` (eqs. (6), (7)),
    over the solutions' 2 pi-equivalents; +inf without solutions.

    Args:
        wrapped_only: Joints measured to the wrapped solution value only. By default the elbow:
            every configuration with the elbow within 0.14 rad of +-pi is a self-collision in
            this model (the forearm folds into the upper arm; tested), so an elbow equivalent
            across +-pi cannot be reached by a collision-free motion, and the gap guides
            motions that are executed (collision-checked) while driving.
    """
    sols = np.asarray(solutions, dtype=float).reshape(-1, 6)
    if len(sols) == 0:
        return float("inf")
    targets = nearest_equivalent(q, sols, lower, upper)
    for j in wrapped_only:
        targets[:, j] = sols[:, j]
    j = list(joints)
    return float(np.abs(targets[:, j] - np.asarray(q, float)[j]).max(axis=1).min())


def rotate_translate_rotate_time(
    start: np.ndarray, goal: np.ndarray, v_max: float = 0.1, omega_max: float = 0.25
) -> np.ndarray:
    """Navigation time (s) of a unicycle that turns toward the goal, drives straight, turns.

    Obstacle-free and at the velocity limits (accelerations neglected, as in the paper's stepped
    environment). Poses (x, y, theta), shape (..., 3).
    """
    s, g = np.asarray(start, float), np.asarray(goal, float)
    dx, dy = g[..., 0] - s[..., 0], g[..., 1] - s[..., 1]
    dist = np.hypot(dx, dy)
    heading = np.where(dist > 1e-12, np.arctan2(dy, dx), s[..., 2])
    # Driving backwards is allowed (|v| <= v_max), so a turn never exceeds pi/2 toward the line.
    turn1 = wrap_angle(heading - s[..., 2])
    back = np.abs(turn1) > np.pi / 2
    turn1 = np.where(back, wrap_angle(turn1 + np.pi), turn1)
    drive_heading = s[..., 2] + turn1
    turn2 = wrap_angle(g[..., 2] - drive_heading)
    return (np.abs(turn1) + np.abs(turn2)) / omega_max + dist / v_max


def toppra_joint_motion_time(
    q_from: np.ndarray,
    q_to: np.ndarray,
    v_max=0.5,
    a_max=0.25,
    gridpoints: int = 400,
) -> float:
    """Duration (s) of the same straight-line joint motion time-parametrised by Drake's Toppra.

    The reference the closed form is checked against. Uses an arm-only UR5e plant.

    Args:
        q_from, q_to: Start and goal arm configurations, shape (6,).
        v_max, a_max: Joint limits, scalars or one per joint (6,).
        gridpoints: Toppra discretisation of the path.
    """
    from pydrake.multibody.optimization import Toppra
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.trajectories import PiecewisePolynomial

    from drake_mm.models import add_package

    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_package(parser)
    parser.AddModels(url="package://drake_mm_models/ur5e.urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("ur_base"))
    plant.Finalize()
    q0, q1 = np.asarray(q_from, float), np.asarray(q_to, float)
    path = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack([q0, q1]))
    toppra = Toppra(path, plant, np.linspace(0.0, 1.0, gridpoints))
    n = plant.num_velocities()
    v, a = joint_limits(v_max, "v_max", n), joint_limits(a_max, "a_max", n)
    toppra.AddJointVelocityLimit(-v, v)
    toppra.AddJointAccelerationLimit(-a, a)
    s_traj = toppra.SolvePathParameterization()
    if s_traj is None:
        raise RuntimeError("Toppra failed to parametrise the path")
    return float(s_traj.end_time())


def braking_cap(
    delta: np.ndarray, qdot: np.ndarray, v0: np.ndarray, accel: np.ndarray, dt: float
) -> float:
    """The largest factor in [0, 1] by which the joint velocities ``qdot`` (6,) can be
    scaled so that every joint, moving at ``v0`` (6,) and ramping toward its scaled command
    within its acceleration limit ``accel`` (6,) for one step of ``dt`` s, then braking to
    rest at that limit, stops short of ``delta`` (6,), the distance to the waypoint (rad)."""
    direction = np.sign(delta)
    u0, goal = direction * v0, np.abs(delta)

    def travel(u1: np.ndarray) -> np.ndarray:  # along delta, over the step and the braking
        ue = u0 + np.clip(u1 - u0, -accel * dt, accel * dt)
        t_ramp = np.abs(ue - u0) / accel
        return (u0 + ue) / 2 * t_ramp + ue * (dt - t_ramp) + np.sign(ue) * ue**2 / (2 * accel)

    u_cmd = direction * qdot  # >= 0: the synchronised command points along delta
    moving = u_cmd > 0
    if not np.any(moving) or np.all(travel(u_cmd)[moving] <= goal[moving]):
        return 1.0
    lo, hi = 0.0, 1.0  # travel grows with the factor: bisect for the largest that fits
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if np.all(travel(mid * u_cmd)[moving] <= goal[moving]):
            lo = mid
        else:
            hi = mid
    return lo

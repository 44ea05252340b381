"""Time models: synchronised minimum-time joint motion and base navigation time.

Joint motion: every joint follows a trapezoidal (or triangular) velocity profile under the same
|qdot| <= v_max and |qddot| <= a_max; the motion is synchronised, so its duration is that of the
joint with the largest travel. Checked against Drake's Toppra in the tests.
"""

import numpy as np

from drake_mm.se2 import wrap_angle


def single_joint_time(distance: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """Minimum time (s) to travel ``distance`` (rad, any shape) from rest to rest.

    Trapezoid when the joint reaches v_max (|D| >= v^2/a): T = |D|/v + v/a; otherwise a
    triangle: T = 2 sqrt(|D|/a).
    """
    D = np.abs(np.asarray(distance, dtype=float))
    return np.where(D >= v_max**2 / a_max, D / v_max + v_max / a_max, 2.0 * np.sqrt(D / a_max))


def joint_motion_time(
    q_from: np.ndarray, q_to: np.ndarray, v_max: float = 0.5, a_max: float = 0.25
) -> np.ndarray:
    """Synchronised minimum-time duration (s) of a joint-space straight-line motion.

    Args:
        q_from: Start configuration(s), shape (..., n).
        q_to: Goal configuration(s), broadcastable to q_from.
        v_max: Joint speed limit (rad/s), the same for every joint.
        a_max: Joint acceleration limit (rad/s^2).

    Returns:
        Durations, shape (...).
    """
    if v_max <= 0 or a_max <= 0:
        raise ValueError(f"limits must be positive, got v_max={v_max}, a_max={a_max}")
    d = np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float)
    return single_joint_time(np.abs(d).max(axis=-1), v_max, a_max)


def grasp_time(
    q_from: np.ndarray, solutions: np.ndarray, v_max: float = 0.5, a_max: float = 0.25
) -> tuple[float, int]:
    """Manipulation time to the fastest IK solution and its index.

    Args:
        q_from: Arm configuration at the grasp decision, shape (6,).
        solutions: IK solutions, shape (K, 6), K >= 1.

    Returns:
        (time in s, index of the chosen solution).
    """
    sols = np.asarray(solutions, dtype=float).reshape(-1, 6)
    if len(sols) == 0:
        raise ValueError("grasp_time needs at least one IK solution")
    t = joint_motion_time(q_from, sols, v_max, a_max)
    k = int(np.argmin(t))
    return float(t[k]), k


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
    v_max: float = 0.5,
    a_max: float = 0.25,
    gridpoints: int = 400,
) -> float:
    """Duration (s) of the same straight-line joint motion time-parametrised by Drake's Toppra.

    The reference the closed form is checked against. Uses an arm-only UR5e plant.

    Args:
        q_from, q_to: Start and goal arm configurations, shape (6,).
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
    toppra.AddJointVelocityLimit(-v_max * np.ones(n), v_max * np.ones(n))
    toppra.AddJointAccelerationLimit(-a_max * np.ones(n), a_max * np.ones(n))
    s_traj = toppra.SolvePathParameterization()
    if s_traj is None:
        raise RuntimeError("Toppra failed to parametrise the path")
    return float(s_traj.end_time())

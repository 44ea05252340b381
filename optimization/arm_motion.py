"""Joint-space arm motions for the pre-grasp approach: straight lines, or a detour through an
upright configuration when the straight line collides with the robot itself or its base."""

import numpy as np

from drake_mm.collision import CollisionChecker
from drake_mm.grasp_motion import detour_waypoints
from drake_mm.station import Station

_FAR = np.array([50.0, 50.0, 0.0])  # a base pose far from the table: only self/base matter


def segment_collision_free(
    checker: CollisionChecker,
    station: Station,
    q0: np.ndarray,
    q1: np.ndarray,
    resolution: float = 0.05,
) -> bool:
    """Whether the joint-space segment q0 -> q1 is free of self/base collisions, checked every
    ``resolution`` rad of the largest joint travel (base placed far from the table)."""
    n = max(2, int(np.ceil(np.abs(q1 - q0).max() / resolution)) + 1)
    for s in np.linspace(0.0, 1.0, n):
        checker.set_positions(station.full_q(_FAR, q0 + s * (q1 - q0)))
        if checker.in_collision():
            return False
    return True


def plan_arm_motion(
    station: Station, q_from: np.ndarray, q_to: np.ndarray, checker: CollisionChecker | None = None
) -> list[np.ndarray]:
    """Waypoints (excluding q_from, ending at q_to) of a self-collision-free joint motion.

    Tries the straight line, then single-waypoint detours through a fixed set of raised arm
    configurations (pan of either end, shoulder/elbow/wrist-1 from a small grid, wrists of
    either end), shortest first; returns the straight line if nothing is free (the stepped
    scene will then report the collision). Deterministic.
    """
    checker = checker or CollisionChecker(station)
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    if segment_collision_free(checker, station, q_from, q_to):
        return [q_to]
    for mid in detour_waypoints(q_from, q_to):
        if segment_collision_free(checker, station, q_from, mid) and segment_collision_free(
            checker, station, mid, q_to
        ):
            return [mid, q_to]
    return [q_to]

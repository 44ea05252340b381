"""The planner interface shared by PBP, MDI, MNI and MNMM, and what they all consume."""

import dataclasses as dc
import time
from typing import Protocol

import numpy as np

from drake_mm.ik_set import IkSetSolver
from drake_mm.station import Station
from optimization.irm import Irm
from optimization.navigation import Path, plan_path


@dc.dataclass
class PlanningContext:
    """What every planner reads: the station, its IK-set solver and the IRM."""

    station: Station
    irm: Irm
    solver: IkSetSolver

    @classmethod
    def create(cls, station: Station, irm: Irm) -> "PlanningContext":
        return cls(station, irm, IkSetSolver(station))


@dc.dataclass
class Plan:
    """A planned base pose for grasping (and, for MNMM, a pre-grasp arm configuration).

    Attributes:
        method: Planner name.
        base_goal: Base pose (x, y, theta) in W to drive to.
        path: Closed-form collision-free path from the planning pose to base_goal.
        q_pregrasp: Arm configuration to adopt while driving; None keeps the tucked arm.
        expected_ik: |IK| at base_goal for the object estimate the plan used.
        objective: The planner's objective value at the plan (s).
        compute_s: Wall time spent planning (s).
        object_estimate: The object-pose estimate (x, y, yaw) in W the plan was made for.
    """

    method: str
    base_goal: np.ndarray
    path: Path
    q_pregrasp: np.ndarray | None
    expected_ik: int
    objective: float
    compute_s: float = 0.0
    object_estimate: np.ndarray = dc.field(default_factory=lambda: np.zeros(3))


class Planner(Protocol):
    """Plans from the robot's pose and an object-pose estimate (both planar, in W)."""

    name: str

    def plan(self, start: np.ndarray, object_estimate: np.ndarray) -> Plan | None:
        """A plan, or None when no valid base pose exists for this estimate."""
        ...


def rtr_time(start: np.ndarray, goals: np.ndarray, v_max: float, omega_max: float) -> np.ndarray:
    """Obstacle-free turn-drive-turn time, vectorised over goals (N, 3): a cheap screening
    estimate (the exact cost is :func:`optimization.navigation.plan_path`)."""
    from drake_mm.timing import rotate_translate_rotate_time

    return rotate_translate_rotate_time(
        np.broadcast_to(start, goals.shape), goals, v_max, omega_max
    )


def smallest(x: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` smallest entries of ``x`` in increasing order, ties by index:
    ``np.argsort(x, kind="stable")[:k]`` without sorting all of ``x``."""
    x = np.asarray(x)
    if k >= len(x):
        return np.argsort(x, kind="stable")
    kth = np.partition(x, k - 1)[k - 1]
    cand = np.flatnonzero(x <= kth)
    return cand[np.argsort(x[cand], kind="stable")][:k]


def best_by_exact_time(
    ctx: PlanningContext,
    start: np.ndarray,
    candidates: np.ndarray,
    screen_cost: np.ndarray,
    bonus: np.ndarray,
    k: int = 48,
) -> tuple[int, Path, float] | None:
    """Among candidate base poses (N, 3), the one minimising exact path time - bonus.

    The ``k`` best by ``screen_cost`` (a cheap estimate of time - bonus) are re-scored with the
    closed-form collision-free path. Returns (index, path, objective) or None.
    """
    order = smallest(screen_cost, k)
    best: tuple[int, Path, float] | None = None
    for i in order:
        path = plan_path(ctx.station, start, candidates[i])
        obj = path.time - bonus[i]
        if np.isfinite(path.time) and (best is None or obj < best[2]):
            best = (int(i), path, float(obj))
    return best


class Timer:
    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0

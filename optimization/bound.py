"""The per-scene lower bound on total time (navigation + grasp) that every method is measured
against.

Navigation part. Whatever it does, a unicycle within |v| <= v_max and |omega| <= omega_max
needs at least ``max(d / v_max, |dtheta| / omega_max)`` to move its centre by d and turn by
dtheta (obstacles and the non-holonomic constraint only make it slower). The bound minimises
that over every base pose whose IK set for the *true* object pose is non-empty, taken from the
inverse reachability map: each IRM cell stands for the box of half a grid step around it (so d
and dtheta are reduced by the cell's half-diagonal and half its yaw step, which keeps the bound
below poses between grid points). Every method drives in whole control steps, so the time is
rounded up to a multiple of ``control.dt``.

Grasp part. The arm may move during the drive. In the stepped scene its velocity is piecewise
constant per step (no acceleration limit while driving), so after k steps joint j has covered at
most ``v_j k dt`` of its travel D_j from the tucked configuration to the solution (nearest
2 pi-equivalent). What remains needs at least the rest-to-rest time of a single joint under its
limits, ``max_j T_j(max(0, D_j - v_j k dt))``. The bound takes the least k dt + that over every
cell, every solution of the cell, and every whole number of steps k from the cell's least
navigation steps on (waiting at the cell can only help when the remaining motion is short).
With ~10 steps of driving (15 s at 0.5 rad/s) against joint travels below 2 pi this part is
almost always 0 s.

What it assumes: the IRM grid resolution (2 cm, 5 deg by default) captures the set of valid
base poses up to half a cell; time is counted as every method in this project counts it (whole
control steps of navigation, the grasp decision itself free, the trapezoidal grasp profile).
"""

import dataclasses as dc

import numpy as np

from drake_mm.config import Scenario
from drake_mm.scenes import Scene
from drake_mm.se2 import wrap_angle
from drake_mm.timing import nearest_equivalent, single_joint_time
from optimization.irm import Irm

_WAIT_STEPS = 12  # extra whole steps of waiting tried at a cell (ample: 18 s at dt = 1.5 s)


@dc.dataclass(frozen=True)
class SceneBound:
    """The lower bound of one scene (s) and the IRM cell (base pose in W) that attains it."""

    nav_time: float
    manip_time: float
    base_pose: np.ndarray

    @property
    def total_time(self) -> float:
        return self.nav_time + self.manip_time


class LowerBound:
    """Computes :class:`SceneBound` s from one IRM (built for the scenario's grid).

    Args:
        scenario: Limits, control step and tucked configuration.
        irm: The inverse reachability map (cells with a non-empty IK set only).
    """

    def __init__(self, scenario: Scenario, irm: Irm):
        self.scenario = scenario
        self.irm = irm
        g = irm.grid
        self.half_diag = np.sqrt(2.0) * g["position_step"] / 2.0
        self.half_yaw = np.deg2rad(g["yaw_step_deg"]) / 2.0
        sc = scenario
        # Joint travel from the tucked configuration to every stored solution, (S, 6).
        q0 = np.asarray(sc.arm.tucked, float)
        lim = 2.0 * np.pi
        targets = nearest_equivalent(q0, irm.solutions.astype(float), -lim, lim)
        self._travel = np.abs(targets - q0)
        self._cell_of_solution = np.repeat(np.arange(len(irm)), np.diff(irm.sol_offsets))

    def nav_steps(self, start: np.ndarray, object_pose: np.ndarray) -> np.ndarray:
        """Least whole control steps to reach each IRM cell for this object pose, shape (M,)."""
        sc = self.scenario
        cells = self.irm.to_world(np.asarray(object_pose, float))
        d = np.hypot(cells[:, 0] - start[0], cells[:, 1] - start[1])
        dth = np.abs(wrap_angle(cells[:, 2] - start[2]))
        t = np.maximum(
            np.maximum(d - self.half_diag, 0.0) / sc.base.v_max,
            np.maximum(dth - self.half_yaw, 0.0) / sc.base.omega_max,
        )
        return np.ceil(t / sc.control.dt - 1e-9).astype(int)

    def scene_bound(self, start: np.ndarray, object_pose: np.ndarray) -> SceneBound:
        """The bound for a start pose and the true object pose (both planar, in W)."""
        sc = self.scenario
        dt = sc.control.dt
        steps = self.nav_steps(np.asarray(start, float), object_pose)  # (M,)
        v, a = sc.arm.velocity_limits(), sc.arm.acceleration_limits()
        k0 = steps[self._cell_of_solution]  # (S,)
        best_total, best_cell, best_manip = np.inf, -1, 0.0
        # Arriving (or having waited) at step L costs at least L dt: try L = k_min, k_min + 1,
        # ... with every solution whose cell is reachable by then, until no later L can win.
        k_min = int(k0.min())
        for L in range(k_min, k_min + _WAIT_STEPS + 1):
            if best_total <= L * dt + 1e-12:
                break
            idx = np.flatnonzero(k0 <= L)
            left = np.maximum(self._travel[idx] - v * (L * dt), 0.0)  # (n, 6)
            manip = np.max([single_joint_time(left[:, j], v[j], a[j]) for j in range(6)], axis=0)
            i = int(np.argmin(manip))
            if L * dt + manip[i] < best_total - 1e-12:
                best_total = float(L * dt + manip[i])
                best_cell = int(self._cell_of_solution[idx[i]])
                best_manip = float(manip[i])
        nav = best_total - best_manip
        cell = self.irm.to_world(np.asarray(object_pose, float))[best_cell]
        return SceneBound(round(nav, 9), best_manip, cell)

    def __call__(self, scene: Scene) -> dict:
        """The bound's columns of a scene's episode rows."""
        b = self.scene_bound(np.asarray(scene.base_pose), np.asarray(scene.object_pose))
        return {
            "bound_nav_time": b.nav_time,
            "bound_manip_time": b.manip_time,
            "bound_total_time": b.total_time,
        }

"""Layer 1's shaped reward: the time to go to the nearest robust base pose (``train
--layer1-shaping C``; issue 19, deliverable 4's levers).

With ``layer1_reach`` layer 1's episode ends at the first base pose from which the grasp is
robust by k noise standard deviations (:meth:`rl.envs.PreGraspEnv.robust_here`), and eq. (2)
says nothing about the way there but its time penalty: pi_base has to find the robust region
by trial. Potential-based shaping (Ng, Harada and Russell, ICML 1999) tells it how far that
region is without changing which policy is optimal::

    F(s, s') = C * (gamma * Phi(s') - Phi(s)),    Phi(s) = -tau_time * T(s) / dt

T(s) is the holonomic time max(|dp| / v_max, |dtheta| / omega_max) — a lower bound of the
drive's — to the nearest cell of the inverse reachability map (:mod:`drake_mm.irm`) that stays
in the map under every +-k sigma shift of the object (:func:`robust_cells`). The eroded cells
are a conservative inner part of the robust region: of 300 kept cells of the default map 297
pass the environment's ground-truth check, of 300 dropped ones 150 do
(``tests/test_reach.py``); 78,630 of the 100,966 cells are kept at 2 sigma.
One step that makes the most progress earns tau_time back, the time penalty it paid; a step
that drives away pays up to twice. The potential reads the true object pose, as every reward
does; the policy never sees it. Its cost is a nearest-cell search over the kept cells, 1.5 ms
per step, paid only when C > 0.
"""

import dataclasses as dc

import numpy as np

from drake_mm.config import Scenario
from drake_mm.irm import Irm, irm_key, load_or_build_irm
from drake_mm.noise import PoseNoiseModel
from drake_mm.se2 import relative, wrap_angle


@dc.dataclass(frozen=True)
class _GridIndex:
    """Integer codes of the IRM grid's cells (:func:`drake_mm.irm.grid_poses`): x, y are
    multiples of ``position_step``, theta is -pi plus a multiple of ``yaw_step``."""

    position_step: float
    yaw_step: float
    n_xy: int  # |x|, |y| <= n_xy steps
    n_yaw: int

    @classmethod
    def of(cls, grid: dict) -> "_GridIndex":
        step, yaw = grid["position_step"], np.deg2rad(grid["yaw_step_deg"])
        return cls(step, yaw, int(np.floor(grid["radius_max"] / step)) + 2, round(2 * np.pi / yaw))

    def codes(self, poses: np.ndarray) -> np.ndarray:
        """The code of the grid cell nearest to each pose (N, 3), shape (N,); -1 off the grid."""
        ix = np.rint(poses[:, 0] / self.position_step).astype(np.int64)
        iy = np.rint(poses[:, 1] / self.position_step).astype(np.int64)
        k = np.mod(np.rint((poses[:, 2] + np.pi) / self.yaw_step).astype(np.int64), self.n_yaw)
        span = 2 * self.n_xy + 1
        inside = (np.abs(ix) <= self.n_xy) & (np.abs(iy) <= self.n_xy)
        return np.where(inside, ((ix + self.n_xy) * span + iy + self.n_xy) * self.n_yaw + k, -1)


def robust_cells(irm: Irm, noise: PoseNoiseModel, sigmas: float) -> np.ndarray:
    """Which cells of a map stay in it under the grasp check's shifts, shape (M,) bool.

    Cell i is the base pose X_OB in the object frame; the object seen from that base is
    X_BO = X_OB^-1. For each offset d of ``noise.shifts(X_BO, sigmas)`` (+-k sigma along x, y
    and yaw of the base frame, at the cell's distance), the base pose in the frame of the
    shifted object, (X_BO + d)^-1, is rounded to the grid: the cell is robust when every one of
    them is a cell of the map. The ground truth this approximates on the grid is
    :meth:`rl.envs.PreGraspEnv.robust_here`: the IK set non-empty for the object and each of
    its shifts.
    """
    index = _GridIndex.of(irm.grid)
    valid = np.sort(index.codes(irm.poses))
    zero = np.zeros((len(irm.poses), 3))
    pose_BO = relative(irm.poses, zero)  # (M, 3)
    offsets = np.stack([np.stack(noise.shifts(p, sigmas)) for p in pose_BO])  # (M, K, 3)
    robust = np.ones(len(irm.poses), bool)
    for k in range(offsets.shape[1]):
        shifted = relative(pose_BO + offsets[:, k], zero)  # the base in the shifted object's frame
        codes = index.codes(shifted)
        at = np.minimum(np.searchsorted(valid, codes), len(valid) - 1)
        robust &= valid[at] == codes
    return robust


class RobustTimeToGo:
    """T(s) of the module docstring: the holonomic time from a base pose to the nearest of a
    set of base poses given in the object frame.

    Args:
        cells: The target base poses (x, y, theta) in the object frame, shape (M, 3), M >= 1.
        v_max, omega_max: The base's speed limits (m/s, rad/s).
    """

    def __init__(self, cells: np.ndarray, v_max: float, omega_max: float):
        cells = np.asarray(cells, float).reshape(-1, 3)
        if not len(cells):
            raise ValueError("RobustTimeToGo needs at least one target base pose")
        self.cells, self.v_max, self.omega_max = cells, float(v_max), float(omega_max)

    @classmethod
    def for_scenario(cls, scenario: Scenario, noise: PoseNoiseModel, sigmas: float):
        """The map's cells robust by ``sigmas`` (:func:`robust_cells`) for the scenario's map
        (built and cached on first use, :func:`drake_mm.irm.load_or_build_irm`) and base.

        Raises:
            ValueError: no cell of the map is robust (noise too large for any grasp)."""
        cells = _robust_cells_of(scenario, noise, float(sigmas))
        if not len(cells):
            raise ValueError(
                f"no base pose of the IRM is robust by {sigmas:g} sigma under noise "
                f"{noise.position_per_m:g} m/m, {noise.yaw_per_m:g} rad/m: layer 1's shaping "
                "has no target"
            )
        return cls(cells, scenario.base.v_max, scenario.base.omega_max)

    def __call__(self, base_pose: np.ndarray, object_pose: np.ndarray) -> float:
        """T (s) from a base pose to the nearest target for an object pose (both planar, W)."""
        b = relative(np.asarray(object_pose, float), np.asarray(base_pose, float))  # X_OB
        dp = np.hypot(self.cells[:, 0] - b[0], self.cells[:, 1] - b[1]) / self.v_max
        dtheta = np.abs(wrap_angle(self.cells[:, 2] - b[2])) / self.omega_max
        return float(np.min(np.maximum(dp, dtheta)))


#: The robust cells this process computed, by (map key, noise, sigmas): a training run builds
#: its layer-1 environment and its validation environment from the same map.
_CELLS: dict[tuple[str, PoseNoiseModel, float], np.ndarray] = {}


def _robust_cells_of(scenario: Scenario, noise: PoseNoiseModel, sigmas: float) -> np.ndarray:
    key = (irm_key(scenario), noise, sigmas)
    if key not in _CELLS:
        irm = load_or_build_irm(scenario, progress=False)
        _CELLS[key] = irm.poses[robust_cells(irm, noise, sigmas)]
    return _CELLS[key]


class ReachShaping:
    """Layer 1's shaping term F(s, s') (the module docstring) over an environment's true
    base and object poses; :class:`rl.layers.BaseLayerEnv` adds it as the term ``reach``.

    Args:
        time_to_go: T of the module docstring.
        weight: C (0: no shaping).
        gamma: The learner's discount.
        tau_time, dt: Eq. (2)'s time penalty per step and the control step (s).
    """

    def __init__(
        self, time_to_go: RobustTimeToGo, weight: float, gamma: float, tau_time: float, dt: float
    ):
        self.time_to_go, self.weight, self.gamma = time_to_go, float(weight), float(gamma)
        self.tau_time, self.dt = float(tau_time), float(dt)
        self._phi = 0.0

    def potential(self, base_pose: np.ndarray, object_pose: np.ndarray) -> float:
        """Phi = -tau_time * T / dt (eq. (2)'s units, before ``rewards.scale``)."""
        return -self.tau_time * self.time_to_go(base_pose, object_pose) / self.dt

    def reset(self, base_pose: np.ndarray, object_pose: np.ndarray) -> None:
        """Phi of an episode's first state."""
        self._phi = self.potential(base_pose, object_pose)

    def step(self, base_pose: np.ndarray, object_pose: np.ndarray) -> float:
        """F for the step that ended at these poses (the state it left: the last call's)."""
        phi = self.potential(base_pose, object_pose)
        term, self._phi = self.weight * (self.gamma * phi - self._phi), phi
        return term


__all__ = ["ReachShaping", "RobustTimeToGo", "robust_cells"]

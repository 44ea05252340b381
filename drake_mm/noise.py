"""Distance-proportional pose noise of the object estimate (DESIGN.md, paper Section VI-A)."""

import dataclasses as dc

import numpy as np

from drake_mm.config import NoiseConfig
from drake_mm.se2 import wrap_angle


@dc.dataclass(frozen=True)
class PoseNoiseModel:
    """Gaussian noise on a planar object pose seen from the robot.

    sigma_xy = position_per_m * d per planar axis and sigma_yaw = yaw_per_m * d, where d is the
    object-to-robot distance (m). Zero factors give ground truth.
    """

    position_per_m: float = 0.01
    yaw_per_m: float = 0.01

    @classmethod
    def from_config(cls, config: NoiseConfig, scale: float = 1.0) -> "PoseNoiseModel":
        """The model of a scenario's noise block, optionally scaled (0 = ground truth)."""
        return cls(config.position_per_m * scale, config.yaw_per_m * scale)

    def sigmas(self, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sigma_xy in m, sigma_yaw in rad) at a distance (m)."""
        d = np.asarray(distance, dtype=float)
        return self.position_per_m * d, self.yaw_per_m * d

    def shifts(self, pose_BO: np.ndarray, sigmas: float) -> list[np.ndarray]:
        """Offsets of an object pose seen from the robot (x, y, yaw in the base frame): zero,
        then +-``sigmas`` standard deviations at its distance along x, y and yaw, an axis
        without noise (or ``sigmas`` 0) left out — up to 7 offsets of shape (3,). What the
        grasp check and its ground-truth counterpart add to a pose to make a grasp robust."""
        s_xy, s_yaw = self.sigmas(np.hypot(pose_BO[0], pose_BO[1]))
        out = [np.zeros(3)]
        for axis, s in ((0, s_xy), (1, s_xy), (2, s_yaw)):
            if s > 0 and sigmas > 0:
                out += [sign * sigmas * s * np.eye(3)[axis] for sign in (-1.0, 1.0)]
        return out

    def observe(self, pose_BO: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy observation of the object pose (x, y, yaw) in the base frame, shape (3,).

        The distance is that of the true pose; one fresh draw per call.
        """
        pose_BO = np.asarray(pose_BO, dtype=float)
        if not np.all(np.isfinite(pose_BO)):
            raise ValueError(f"object pose must be finite, got {pose_BO}")
        s_xy, s_yaw = self.sigmas(np.hypot(pose_BO[0], pose_BO[1]))
        e = rng.standard_normal(3)
        return np.array(
            [
                pose_BO[0] + s_xy * e[0],
                pose_BO[1] + s_xy * e[1],
                float(wrap_angle(pose_BO[2] + s_yaw * e[2])),
            ]
        )

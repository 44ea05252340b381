"""Forward kinematics, Jacobians and Yoshikawa manipulability through Drake's plant."""

import dataclasses as dc

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

from drake_mm.station import Station


@dc.dataclass
class FkResult:
    """Poses in the world (4x4): arm DH base A, flange F, TCP T."""

    X_WA: np.ndarray
    X_WF: np.ndarray
    X_WT: np.ndarray


class Kinematics:
    """Drake FK / Jacobians of a station's robot, on a context of its own.

    Args:
        station: The station whose plant is evaluated.
    """

    def __init__(self, station: Station):
        self.station = station
        self.context = station.plant.CreateDefaultContext()
        self._arm = station.plant.GetModelInstanceByName("ur5e")
        self._base = station.plant.GetModelInstanceByName("mobile_base")

    def set(self, base_pose: np.ndarray, q_arm: np.ndarray) -> None:
        """Sets the base pose (x, y, theta) in W and the six arm angles (rad)."""
        plant = self.station.plant
        plant.SetPositions(self.context, self._base, np.asarray(base_pose, float))
        plant.SetPositions(self.context, self._arm, np.asarray(q_arm, float))

    def fk(self, base_pose: np.ndarray, q_arm: np.ndarray) -> FkResult:
        """World poses of A, F and T for a base pose and arm configuration."""
        self.set(base_pose, q_arm)
        f, plant = self.station.frames, self.station.plant

        def pose(name: str) -> np.ndarray:
            return plant.CalcRelativeTransform(self.context, f["world"], f[name]).GetAsMatrix4()

        return FkResult(pose("arm_base"), pose("flange"), pose("tcp"))

    def arm_fk(self, q_arm: np.ndarray) -> np.ndarray:
        """X_AF (4x4) of the flange in the DH base frame from Drake, for q_arm of shape (6,)."""
        plant, f = self.station.plant, self.station.frames
        plant.SetPositions(self.context, self._arm, np.asarray(q_arm, float))
        return plant.CalcRelativeTransform(self.context, f["arm_base"], f["flange"]).GetAsMatrix4()

    def arm_jacobian(self, q_arm: np.ndarray) -> np.ndarray:
        """Geometric Jacobian (6x6) of the flange w.r.t. the arm joints, expressed in A.

        Rows are (angular, translational) velocity of F measured in A; columns the six joints.
        """
        plant, f = self.station.plant, self.station.frames
        plant.SetPositions(self.context, self._arm, np.asarray(q_arm, float))
        J = plant.CalcJacobianSpatialVelocity(
            self.context,
            JacobianWrtVariable.kV,
            f["flange"],
            np.zeros(3),
            f["arm_base"],
            f["arm_base"],
        )
        return J[:, self.station.arm_q]

    def manipulability(self, q_arm: np.ndarray) -> float:
        """Yoshikawa manipulability sqrt(det(J J^T)) of the arm at q_arm.

        For the square 6x6 arm Jacobian this equals |det J|, independent of the reference point
        and the frame the Jacobian is expressed in.
        """
        J = self.arm_jacobian(q_arm)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def manipulabilities(self, q_arm: np.ndarray) -> np.ndarray:
        """Manipulability of a batch of arm configurations, shape (N, 6) -> (N,)."""
        return np.array([self.manipulability(q) for q in np.atleast_2d(q_arm)])

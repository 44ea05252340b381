"""IK sets of a base pose: every analytic UR5e branch to every grasp, filtered by joint limits and
Drake SceneGraph collisions, with the reason each rejected branch was rejected.

Two paths compute the same set:

* :class:`IkSetSolver` (fast): analytic branches (:func:`drake_mm.ur_kinematics.analytic_ik`),
  wrapped to (-pi, pi], joint limits, then ``HasCollisions`` on the station's SceneGraph.
* :func:`drake_program_ik_set` (reference): one Drake ``InverseKinematics`` program per grasp
  and analytic seed, with position, orientation and minimum-distance constraints, solved by
  SNOPT; successful, distinct solutions form the set.
"""

import dataclasses as dc

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import SnoptSolver, Solve, SolverOptions

from drake_mm.collision import CollisionChecker
from drake_mm.se2 import planar_to_matrix
from drake_mm.station import Station
from drake_mm.ur_kinematics import analytic_ik, wrap_to_pi


@dc.dataclass
class Rejected:
    """An IK branch that is not in the set, and why ("joint limits", "collision: ...")."""

    q: np.ndarray
    reason: str


@dc.dataclass
class GraspIk:
    """IK result for one grasp.

    Attributes:
        name: Grasp name.
        X_WF: Flange pose (4x4, in W) that realises the grasp.
        solutions: Accepted joint configurations, shape (K, 6), rad, wrapped to (-pi, pi].
        rejected: Branches that exist kinematically but were rejected.
    """

    name: str
    X_WF: np.ndarray
    solutions: np.ndarray
    rejected: list[Rejected]


@dc.dataclass
class IkSet:
    """The IK set of one base pose (all grasps)."""

    base_pose: np.ndarray
    object_pose: np.ndarray
    X_WA: np.ndarray
    grasps: list[GraspIk]

    @property
    def count(self) -> int:
        """|IK|: the number of accepted configurations over all grasps."""
        return int(sum(len(g.solutions) for g in self.grasps))

    def all_solutions(self) -> np.ndarray:
        """All accepted configurations stacked, shape (|IK|, 6)."""
        sols = [g.solutions for g in self.grasps if len(g.solutions)]
        return np.concatenate(sols) if sols else np.zeros((0, 6))

    def solution_grasps(self) -> list[str]:
        """The grasp name of every row of :meth:`all_solutions`."""
        return [g.name for g in self.grasps for _ in range(len(g.solutions))]

    def to_json(self) -> dict:
        """The JSON object printed by ``drake-mm ik --json``."""
        return {
            "base_pose": [float(x) for x in self.base_pose],
            "object_pose": [float(x) for x in self.object_pose],
            "X_WA": self.X_WA.tolist(),
            "grasps": [
                {
                    "name": g.name,
                    "X_WF": g.X_WF.tolist(),
                    "solutions": g.solutions.tolist(),
                    "rejected": [{"q": r.q.tolist(), "reason": r.reason} for r in g.rejected],
                }
                for g in self.grasps
            ],
            "ik_count": self.count,
        }


def _dedupe(q: np.ndarray, tol: float) -> np.ndarray:
    """Drops configurations equal (mod 2 pi, within tol) to an earlier one; q (K, 6)."""
    q = np.asarray(q, dtype=float).reshape(-1, 6)
    if len(q) < 2:
        return q
    diff = np.abs(np.mod(q[:, None] - q[None] + np.pi, 2 * np.pi) - np.pi).max(axis=-1)
    duplicate = np.tril(diff <= tol, -1).any(axis=1)
    return q[~duplicate]


class IkSetSolver:
    """Computes IK sets for a station (fast analytic + SceneGraph path).

    Args:
        station: The station; its grasps, TCP offset and collision filters are used.
    """

    def __init__(self, station: Station):
        self.station = station
        self.checker = CollisionChecker(station)
        X_GF = station.X_FT.inverse()
        # Flange pose in O for each grasp, shape (G, 4, 4).
        self._X_OF = np.stack([(X_OG @ X_GF).GetAsMatrix4() for X_OG in station.X_OG])
        self._X_BA = station.X_BA.GetAsMatrix4()
        self._X_WTop = station.X_WTop.GetAsMatrix4()
        self._base_instance = station.plant.GetModelInstanceByName("mobile_base")
        self._object_instance = station.plant.GetModelInstanceByName("object")

    def X_WA(self, base_pose: np.ndarray) -> np.ndarray:
        """Pose (4x4) in W of the arm DH base frame for a base pose (x, y, theta)."""
        return planar_to_matrix(base_pose) @ self._X_BA

    def X_WO(self, object_pose: np.ndarray) -> np.ndarray:
        """Pose (4x4) in W of the object frame for its (x, y, yaw) on the table top."""
        return self._X_WTop @ planar_to_matrix(object_pose)

    def flange_targets(
        self, base_pose, object_pose=(0.0, 0.0, 0.0)
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flange targets of every grasp: (X_AF, X_WF), each of shape (G, 4, 4)."""
        X_WF = self.X_WO(object_pose) @ self._X_OF
        X_AW = np.linalg.inv(self.X_WA(base_pose))
        return X_AW @ X_WF, X_WF

    def branches(self, base_pose, object_pose=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        """Analytic branches to every grasp: q (G, 8, 6) and valid (G, 8)."""
        X_AF, _ = self.flange_targets(base_pose, object_pose)
        return analytic_ik(X_AF)

    def _set_scene(self, base_pose, object_pose) -> None:
        plant, ctx = self.station.plant, self.checker.plant_context
        plant.SetPositions(ctx, self._base_instance, np.asarray(base_pose, float))
        plant.SetPositions(ctx, self._object_instance, np.asarray(object_pose, float))

    def compute(self, base_pose, object_pose=(0.0, 0.0, 0.0), *, reasons: bool = True) -> IkSet:
        """The IK set of a base pose.

        Args:
            base_pose: (x, y, theta) of the base frame B in W (m, rad).
            object_pose: (x, y, yaw) of the object on the table top (m, rad).
            reasons: Name the colliding pairs of rejected branches (slower when many collide).

        Returns:
            The :class:`IkSet`.
        """
        base_pose = np.asarray(base_pose, dtype=float)
        object_pose = np.asarray(object_pose, dtype=float)
        st = self.station
        X_AF, X_WF = self.flange_targets(base_pose, object_pose)
        q_all, valid = analytic_ik(X_AF)
        self._set_scene(base_pose, object_pose)
        lo, hi = st.arm_lower, st.arm_upper
        tol = st.scenario.ik.duplicate_tolerance
        grasps = []
        for g, name in enumerate(st.grasp_names):
            accepted, rejected = [], []
            branches = _dedupe(q_all[g][valid[g]], 1e-9)
            in_limits = np.all((branches >= lo) & (branches <= hi), axis=1)
            for q, ok in zip(branches, in_limits):
                if not ok:
                    rejected.append(Rejected(q, "joint limits"))
                    continue
                self.checker.set_arm(q)
                if self.checker.in_collision():
                    if reasons:
                        why = "; ".join(str(c) for c in self.checker.contacts())
                    else:
                        why = "collision"
                    rejected.append(Rejected(q, f"collision: {why}"))
                else:
                    accepted.append(q)
            grasps.append(
                GraspIk(name, X_WF[g], _dedupe(np.array(accepted).reshape(-1, 6), tol), rejected)
            )
        return IkSet(base_pose, object_pose, self.X_WA(base_pose), grasps)

    def any_solution(self, base_pose, object_pose=(0.0, 0.0, 0.0)) -> bool:
        """Whether the IK set of a base pose is non-empty (``compute(...).count > 0``),
        stopping at the first branch within the joint limits that is collision free."""
        X_AF, _ = self.flange_targets(np.asarray(base_pose, float), object_pose)
        q_all, valid = analytic_ik(X_AF)
        st = self.station
        self._set_scene(base_pose, object_pose)
        for g in range(len(st.grasp_names)):
            for q in _dedupe(q_all[g][valid[g]], 1e-9):
                if np.all((q >= st.arm_lower) & (q <= st.arm_upper)):
                    self.checker.set_arm(q)
                    if not self.checker.in_collision():
                        return True
        return False

    def reachable(self, base_poses, object_pose=(0.0, 0.0, 0.0)) -> np.ndarray:
        """For each of N base poses (N, 3), whether any grasp has an analytic IK branch within
        the joint limits: a necessary condition for a non-empty IK set (collisions are not
        checked), computed for all poses in one vectorised call. Shape (N,), bool."""
        poses = np.asarray(base_poses, dtype=float).reshape(-1, 3)
        X_WF = self.X_WO(object_pose) @ self._X_OF  # (G, 4, 4)
        X_AW = np.linalg.inv(np.stack([self.X_WA(p) for p in poses]))  # (N, 4, 4)
        X_AF = X_AW[:, None] @ X_WF[None]  # (N, G, 4, 4)
        q, valid = analytic_ik(X_AF.reshape(-1, 4, 4))
        st = self.station
        with np.errstate(invalid="ignore"):
            ok = valid & np.all((q >= st.arm_lower) & (q <= st.arm_upper), axis=-1)
        return ok.reshape(len(poses), -1).any(axis=1)

    def in_collision(self, base_pose, object_pose, q_arm) -> bool:
        """Whether the robot at a base pose and arm configuration collides with anything, the
        object placed at ``object_pose`` (collision filters of the station apply)."""
        self._set_scene(base_pose, object_pose)
        self.checker.set_arm(np.asarray(q_arm, dtype=float))
        return self.checker.in_collision()

    def robot_clearance(self, base_pose, object_pose, q_arm, max_distance: float) -> float:
        """Smallest signed distance (m) between the object at ``object_pose`` and the robot
        (arm, gripper, base) at a base pose and arm configuration, capped at
        ``max_distance``."""
        self._set_scene(base_pose, object_pose)
        self.checker.set_arm(np.asarray(q_arm, dtype=float))
        return self.checker.clearance("object", ("arm", "base"), max_distance)

    def count(self, base_pose, object_pose=(0.0, 0.0, 0.0)) -> int:
        """|IK| of a base pose (no reasons kept)."""
        return self.compute(base_pose, object_pose, reasons=False).count


def _violation(checker: CollisionChecker, q: np.ndarray, X_WF: RigidTransform, cfg) -> str:
    """Why a program solution breaks the constraints it was solved under ('' if it does not):
    re-checked with Drake FK and SceneGraph, independently of the solver."""
    st = checker.station
    checker.set_positions(q)
    X = st.plant.CalcRelativeTransform(
        checker.plant_context, st.frames["world"], st.frames["flange"]
    )
    dp = np.abs(X.translation() - X_WF.translation()).max()
    dR = X.rotation().inverse().multiply(X_WF.rotation()).ToAngleAxis().angle()
    if dp > 2 * cfg.position_tolerance:
        return f"position error {dp:.2e} m"
    if dR > 2 * cfg.orientation_tolerance:
        return f"orientation error {dR:.2e} rad"
    d = checker.minimum_distance(cfg.influence_distance)
    if d < cfg.minimum_distance - 1e-9 or checker.in_collision():
        return f"minimum distance {d:.2e} m"
    return ""


def drake_program_ik_set(
    station: Station, base_pose, object_pose=(0.0, 0.0, 0.0), solver: IkSetSolver | None = None
) -> IkSet:
    """The IK set re-derived by Drake ``InverseKinematics`` programs (SNOPT).

    For every grasp and every analytic branch (accepted or not) one program is solved, seeded at
    that branch: flange position and orientation equal to the grasp's flange target (within the
    scenario's tolerances), all unfiltered SceneGraph pairs at least ``ik.minimum_distance``
    apart, joint limits, and the base and object held at the given poses. Distinct successful
    solutions (wrapped to (-pi, pi]) form the set.

    Args:
        station: The station.
        base_pose: (x, y, theta) of B in W.
        object_pose: (x, y, yaw) of the object on the table top.
        solver: An :class:`IkSetSolver` to reuse for the analytic seeds.

    Returns:
        An :class:`IkSet` (rejected seeds carry the solver's failure as reason).
    """
    solver = solver or IkSetSolver(station)
    cfg = station.scenario.ik
    plant, f = station.plant, station.frames
    base_pose = np.asarray(base_pose, float)
    object_pose = np.asarray(object_pose, float)
    q_all, valid = solver.branches(base_pose, object_pose)
    _, X_WF = solver.flange_targets(base_pose, object_pose)
    context = station.diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    checker = CollisionChecker(station)
    # SNOPT's feasibility tolerance is relative to its scaling: results can slip slightly past
    # the bounds, so every result is re-checked below (Drake FK and SceneGraph).
    options = SolverOptions()
    options.SetOption(SnoptSolver.id(), "Major feasibility tolerance", 1e-8)
    grasps = []
    for g, name in enumerate(station.grasp_names):
        X = RigidTransform(X_WF[g])
        ik = InverseKinematics(plant, plant_context, with_joint_limits=True)
        qv = ik.q()
        ik.AddPositionConstraint(
            f["flange"],
            np.zeros(3),
            f["world"],
            X.translation() - cfg.position_tolerance,
            X.translation() + cfg.position_tolerance,
        )
        ik.AddOrientationConstraint(
            f["world"],
            X.rotation(),
            f["flange"],
            X.rotation().inverse().multiply(X.rotation()),
            cfg.orientation_tolerance,
        )
        ik.AddMinimumDistanceLowerBoundConstraint(cfg.minimum_distance, cfg.influence_distance)
        prog = ik.get_mutable_prog()
        for idx, value in zip(station.base_q, base_pose):
            prog.AddBoundingBoxConstraint(value, value, qv[idx])
        for idx, value in zip(station.object_q, object_pose):
            prog.AddBoundingBoxConstraint(value, value, qv[idx])
        accepted, rejected = [], []
        for seed in _dedupe(q_all[g][valid[g]], 1e-9):
            q0 = station.full_q(base_pose, seed, object_pose)
            result = Solve(prog, q0, options)
            if not result.is_success():
                rejected.append(Rejected(seed, f"program failed: {result.get_solution_result()}"))
                continue
            q_sol = result.GetSolution(qv)
            why = _violation(checker, q_sol, X, cfg)
            if why:
                rejected.append(Rejected(seed, f"solver result violates its constraints: {why}"))
            else:
                accepted.append(wrap_to_pi(q_sol[station.arm_q]))
        sols = _dedupe(np.array(accepted).reshape(-1, 6), cfg.duplicate_tolerance)
        grasps.append(GraspIk(name, X_WF[g], sols, rejected))
    return IkSet(base_pose, object_pose, solver.X_WA(base_pose), grasps)

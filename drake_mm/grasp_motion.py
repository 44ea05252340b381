"""The grasp motion after the grasp decision, for every method alike (``grasp_motion.path``).

``straight`` (the default, every committed table so far): the synchronised straight joint-space
motion from the arm at the decision to the fastest IK solution for the true object pose
(:func:`drake_mm.timing.grasp_time`), never checked for collisions.

``pregrasp``: a collision-free motion, through a pre-grasp configuration where needed. Its
candidates, tried fastest first, are for every IK solution q_g

* the direct straight joint motion to q_g (the ``straight`` motion, now checked: free when the
  arm already stands on or near the approach), and
* two rest-to-rest straight joint segments through a *pre-grasp configuration* q_p, the
  analytic IK branch nearest to q_g that puts the TCP ``pregrasp_offset`` (or half, or a
  quarter of it: :data:`PREGRASP_FRACTIONS`) back along the grasp's approach axis (z of the
  grasp frame) with the grasp frame's orientation: q_from -> q_p (the transfer), then
  q_p -> q_g (the approach: the TCP closes the last centimetres along the approach axis).

Segments are timed by :func:`drake_mm.timing.joint_motion_time` and checked against the
station's SceneGraph with the object at its true pose at every ``resolution`` rad of the
largest joint travel, ends included. The first free candidate is the motion. Where every
transfer collides, transfers through one raised waypoint (:func:`detour_waypoints`, the set the
planners' executor uses) are tried, fastest first (at most :data:`MAX_DETOURS` checked). No
free motion: the grasp fails, with the contact categories of the first collision found.

Joint equivalents: transfers go to the nearest 2 pi-equivalent within the joint limits except
at the elbow, which cannot pass +-pi without folding the forearm into the upper arm
(:data:`drake_mm.timing.ELBOW`); the approach moves each joint by its wrapped difference.
"""

import dataclasses as dc
import itertools

import numpy as np

from drake_mm.config import GRASP_PATHS
from drake_mm.ik_set import IkSet, IkSetSolver
from drake_mm.station import Station
from drake_mm.timing import (
    ELBOW,
    grasp_time,
    joint_motion_time,
    nearest_equivalent,
)
from drake_mm.ur_kinematics import analytic_ik, wrap_to_pi

#: Pre-grasp offsets tried, as fractions of ``grasp_motion.pregrasp_offset``.
PREGRASP_FRACTIONS = (1.0, 0.5, 0.25)
#: Transfers through a waypoint checked at most, fastest first, before the grasp is given up.
MAX_DETOURS = 48
#: A pre-grasp branch farther than this (rad, largest joint) from its grasp solution belongs to
#: another arm posture (a wrist flip near a singularity): that solution has no approach.
BRANCH_GAP = 0.6


#: A motion through a pre-grasp configuration: (q_pre, q_grasp, t_transfer, t_approach).
Candidate = tuple[np.ndarray, np.ndarray, float, float]


def backoff_transform(station: Station, distance: float) -> np.ndarray:
    """X_F_Fback (4x4): the flange frame of a grasp moved so that the TCP stands ``distance``
    (m) back along the grasp's approach axis (z of the TCP frame), its orientation kept:
    flange of the grasp @ X_FT @ (TCP moved back) @ X_TF."""
    X_FT = station.X_FT.GetAsMatrix4()
    back = np.eye(4)
    back[2, 3] = -float(distance)
    return X_FT @ back @ np.linalg.inv(X_FT)


def standoff_configuration(
    station: Station, ik_set: IkSet, grasp: int, q_grasp: np.ndarray, X_F_Fback: np.ndarray
) -> np.ndarray | None:
    """The arm configuration of one grasp solution ``q_grasp`` (of ``ik_set.grasps[grasp]``)
    backed off by ``X_F_Fback`` (:func:`backoff_transform`): the analytic IK branch of the
    backed-off flange pose nearest to the solution, wrapped to (-pi, pi]; None when no branch
    lies within :data:`BRANCH_GAP` of it or within the joint limits."""
    X_WF = ik_set.grasps[grasp].X_WF @ X_F_Fback
    q, valid = analytic_ik(np.linalg.inv(ik_set.X_WA) @ X_WF)
    best, gap = None, BRANCH_GAP
    for qb in q[valid]:
        d = float(np.abs(wrap_to_pi(qb - q_grasp)).max())
        if d < gap and np.all((qb >= station.arm_lower) & (qb <= station.arm_upper)):
            best, gap = qb, d
    return best


@dc.dataclass(frozen=True)
class GraspMotion:
    """A planned grasp motion.

    Attributes:
        time: Its duration (s): the sum of the rest-to-rest segments; +inf when none is free.
        waypoints: Configurations after the start, shape (W, 6); the last is the grasp.
            Empty when no motion is free.
        durations: Each segment's duration (s), shape (W,).
        collision: "" when the motion is free (or, for ``straight``, not checked); otherwise
            the contact categories, comma-separated, of the fastest candidate's first
            colliding configuration.
    """

    time: float
    waypoints: np.ndarray
    durations: np.ndarray
    collision: str = ""

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.time))

    @property
    def target(self) -> np.ndarray:
        """The grasp configuration driven to (the last waypoint)."""
        return self.waypoints[-1]


class GraspMotionPlanner:
    """Plans the grasp motion of a station's ``grasp_motion.path`` (or ``path``).

    Args:
        station: The station (its grasps, TCP offset, joint limits and collision filters).
        solver: The IK set solver to check with (default: a new one on ``station``).
        offset: The pre-grasp offset (m; default ``grasp_motion.pregrasp_offset``).
        resolution: Collision-check spacing (rad of the largest joint travel; default
            ``grasp_motion.resolution``).
        path: One of :data:`GRASP_PATHS` (default: the scenario's ``grasp_motion.path``).
    """

    def __init__(
        self,
        station: Station,
        solver: IkSetSolver | None = None,
        offset: float | None = None,
        resolution: float | None = None,
        path: str | None = None,
    ):
        cfg = station.scenario.grasp_motion
        self.path = cfg.path if path is None else path
        if self.path not in GRASP_PATHS:
            raise ValueError(f"grasp motion path must be one of {GRASP_PATHS}, got {self.path!r}")
        self.station = station
        self.solver = solver or IkSetSolver(station)
        self.offset = cfg.pregrasp_offset if offset is None else float(offset)
        self.resolution = cfg.resolution if resolution is None else float(resolution)
        arm = station.scenario.arm
        self.v_max, self.a_max = arm.velocity_limits(), arm.acceleration_limits()
        # d = offset, offset / 2, offset / 4 (the shorter, the less the arm backs off).
        self._X_F_Fpre = [backoff_transform(station, self.offset * d) for d in PREGRASP_FRACTIONS]

    # -- pieces ---------------------------------------------------------------------------------
    def pregrasp_configuration(self, ik_set: IkSet, grasp: int, q_grasp: np.ndarray, k: int = 0):
        """The pre-grasp configuration of one grasp solution at offset
        ``PREGRASP_FRACTIONS[k]`` x ``offset`` (the analytic branch nearest to the solution,
        wrapped to (-pi, pi]); None when no branch lies within :data:`BRANCH_GAP` or the
        joint limits."""
        return standoff_configuration(self.station, ik_set, grasp, q_grasp, self._X_F_Fpre[k])

    def first_collision(self, base_pose, object_pose, q0: np.ndarray, q1: np.ndarray) -> str:
        """ "" when the straight joint segment q0 -> q1 is collision free (both ends included),
        else the contact categories of its first colliding configuration."""
        travel = float(np.abs(q1 - q0).max())
        n = max(2, int(np.ceil(travel / self.resolution)) + 1)
        solver = self.solver
        for s in np.linspace(0.0, 1.0, n):
            if solver.in_collision(base_pose, object_pose, q0 + s * (q1 - q0)):
                cats = sorted({c.category for c in solver.checker.contacts()})
                return ", ".join(cats) or "collision"
        return ""

    def _candidates(self, q_from: np.ndarray, ik_set: IkSet) -> list[Candidate]:
        """(q_pre, q_grasp, t_transfer, t_approach) per grasp solution with an approach."""
        st = self.station
        out = []
        for g, grasp in enumerate(ik_set.grasps):
            for q_g, k in itertools.product(grasp.solutions, range(len(PREGRASP_FRACTIONS))):
                q_p = self.pregrasp_configuration(ik_set, g, q_g, k)
                if q_p is None:
                    continue
                pre = nearest_equivalent(q_from, q_p, st.arm_lower, st.arm_upper)
                pre[ELBOW] = q_p[ELBOW]
                grasp_q = pre + wrap_to_pi(q_g - q_p)
                if np.any(grasp_q < st.arm_lower) or np.any(grasp_q > st.arm_upper):
                    continue
                t1 = float(joint_motion_time(q_from, pre, self.v_max, self.a_max))
                t2 = float(joint_motion_time(pre, grasp_q, self.v_max, self.a_max))
                out.append((pre, grasp_q, t1, t2))
        return out

    # -- the plan -------------------------------------------------------------------------------
    def plan(self, base_pose, object_pose, q_from, ik_set: IkSet | None = None) -> GraspMotion:
        """The grasp motion from ``q_from`` at ``base_pose`` for the object at ``object_pose``
        (its IK set: ``ik_set``, computed when not given): for ``pregrasp`` the fastest
        collision-free one, for ``straight`` the unchecked straight motion of
        :func:`drake_mm.timing.grasp_time`."""
        base_pose = np.asarray(base_pose, float)
        object_pose = np.asarray(object_pose, float)
        q_from = np.asarray(q_from, float)
        if ik_set is None:
            ik_set = self.solver.compute(base_pose, object_pose, reasons=False)
        if self.path == "straight":
            sols = ik_set.all_solutions()
            if not len(sols):
                return _blocked("no IK solution")
            st = self.station
            c = grasp_time(q_from, sols, self.v_max, self.a_max, st.arm_lower, st.arm_upper)
            return GraspMotion(c.time, c.target[None], np.array([c.time]))
        cands = self._candidates(q_from, ik_set)
        # The direct motion to each solution (the straight path of ``straight``), when it is
        # free, is a grasp motion too: the arm already stands on or near the approach.
        direct = []
        for grasp in ik_set.grasps:
            for q_g in grasp.solutions:
                target = nearest_equivalent(
                    q_from, q_g, self.station.arm_lower, self.station.arm_upper
                )
                target[ELBOW] = q_g[ELBOW]
                direct.append(
                    (float(joint_motion_time(q_from, target, self.v_max, self.a_max)), target)
                )
        options = [(t1 + t2, i) for i, (_, _, t1, t2) in enumerate(cands)]
        options += [(t, -1 - i) for i, (t, _) in enumerate(direct)]
        if not options:
            return _blocked("no IK solution")
        first = ""
        approach_free: list[Candidate] = []
        for _, i in sorted(options):
            if i < 0:
                t, target = direct[-1 - i]
                hit = self.first_collision(base_pose, object_pose, q_from, target)
                if not hit:
                    return GraspMotion(t, target[None], np.array([t]))
                first = first or hit
                continue
            pre, grasp_q, t1, t2 = cands[i]
            hit = self.first_collision(base_pose, object_pose, pre, grasp_q)
            if hit:
                first = first or hit
                continue
            approach_free.append(cands[i])
            hit = self.first_collision(base_pose, object_pose, q_from, pre)
            if not hit:
                return GraspMotion(t1 + t2, np.stack([pre, grasp_q]), np.array([t1, t2]))
            first = first or hit
        detour = self._detour(base_pose, object_pose, q_from, approach_free)
        return detour if detour is not None else _blocked(first)

    def _detour(self, base_pose, object_pose, q_from, cands) -> GraspMotion | None:
        """The fastest transfer through one raised waypoint to a candidate with a free
        approach; None when none is free."""
        options = []
        for pre, grasp_q, _, t2 in cands[:3]:
            for mid in detour_waypoints(q_from, pre):
                ta = float(joint_motion_time(q_from, mid, self.v_max, self.a_max))
                tb = float(joint_motion_time(mid, pre, self.v_max, self.a_max))
                options.append((ta + tb + t2, mid, pre, grasp_q, ta, tb, t2))
        options.sort(key=lambda o: o[0])
        checked = 0
        for total, mid, pre, grasp_q, ta, tb, t2 in options:
            if self.solver.in_collision(base_pose, object_pose, mid):
                continue  # the waypoint itself: one query
            checked += 1
            if checked > MAX_DETOURS:
                break
            if not self.first_collision(
                base_pose, object_pose, q_from, mid
            ) and not self.first_collision(base_pose, object_pose, mid, pre):
                return GraspMotion(total, np.stack([mid, pre, grasp_q]), np.array([ta, tb, t2]))
        return None


def detour_waypoints(q_from: np.ndarray, q_to: np.ndarray) -> list[np.ndarray]:
    """Raised arm configurations a transfer q_from -> q_to may pass through when its straight
    line collides: the pan of either end, shoulder / elbow / wrist-1 from a small grid, the
    wrists of either end (144, shortest detour first by the largest joint travel of the two
    legs). Deterministic."""
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    out = []
    for pan in (q_from[0], q_to[0]):
        for q2 in (-np.pi / 2, -2.0, -1.0):
            for q3 in (0.0, 1.0, -1.0):
                for q4 in (-np.pi / 2, np.pi / 2, 0.0, np.pi):
                    for wrist in (q_to[4:], q_from[4:]):
                        out.append(np.array([pan, q2, q3, q4, *wrist]))

    def travel(m):
        return np.abs(m - q_from).max() + np.abs(q_to - m).max()

    return sorted(out, key=travel)


def _blocked(why: str) -> GraspMotion:
    return GraspMotion(float("inf"), np.zeros((0, 6)), np.zeros(0), why or "collision")


__all__ = [
    "BRANCH_GAP",
    "GRASP_PATHS",
    "MAX_DETOURS",
    "PREGRASP_FRACTIONS",
    "GraspMotion",
    "GraspMotionPlanner",
    "detour_waypoints",
]

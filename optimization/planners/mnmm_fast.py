"""MNMM's fast path: the reference's seeds and program, solved with numpy instead of one SNOPT
program per seed (see :mod:`optimization.planners.mnmm`).

* :func:`path_times` — the time of :func:`optimization.navigation.plan_path` from one start to
  many goals at once: the same closed-form path family and the same minimum over its
  candidates, equal to it to rounding (tested).
* :class:`TableClearance` — a conservative arm-table test in numpy (forward kinematics read
  from the plant, balls inside every arm geometry): it rejects only configurations that
  SceneGraph would reject, and SceneGraph decides the rest.
* :class:`FastMnmm` — the planner:

  1. *Seeds*, as the reference finds them: every IRM cell screened by turn-drive-turn time
     minus its manipulability bonus, the best 200 re-scored by exact path time (one vectorised
     call), and in that order each cell's first grasp whose pre-grasp pose has a
     collision-free analytic branch (analytic IK of a chunk of cells at once, the table test,
     then SceneGraph for what is left).
  2. *Polish*, the program over each seed's trust region by enumeration: base poses on a grid
     of the trust region, every analytic branch reaching the (fixed) pre-grasp pose there,
     the exact objective ``T_nav - w * manipulability`` of all of them in numpy (the exact path
     time, where the reference linearises it), then in order of objective the first that keeps
     d_min from everything; refined on finer grids around the best. Reaching the pre-grasp
     pose exactly (analytic IK), the joint limits (wrapped branches) and the trust region hold
     by construction.
  3. The best candidate, the seeds included, whose IK set for the estimate is non-empty (the
     reference's check of its solutions) and stays non-empty when the estimate moves by one
     standard deviation of the scenario's noise model; the best with a non-empty IK set if
     none stays so. (The exact optimum tends to sit on the edge of the region with an IK
     set, where the fresh estimate on arrival finds none and the executor re-plans.)
"""

import dataclasses as dc
from collections.abc import Iterator
from typing import cast

import numpy as np

from drake_mm.collision import CollisionChecker
from drake_mm.noise import PoseNoiseModel
from drake_mm.se2 import compose, planar_to_matrix, relative, wrap_angle
from drake_mm.station import Station
from drake_mm.ur_kinematics import analytic_ik, ur_manipulability
from optimization.navigation import Footprint, circle_path_options
from optimization.planners.base import PlanningContext

# -- navigation time, vectorised over goals ---------------------------------------------------


def _approaches(
    fp: Footprint, poses: np.ndarray, R: float, min_length: float
) -> Iterator[tuple[np.ndarray, float, np.ndarray, np.ndarray]]:
    """``optimization.navigation._approach_options`` for poses (N, 3): yields
    (point (N, 2), direction s, length (N,), valid (N,)) per option."""
    p = poses[:, :2]
    d = np.hypot(p[:, 0], p[:, 1])
    h = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    itself = (d >= R) if min_length <= 0.0 else np.zeros(len(poses), bool)
    if itself.any():
        yield p.copy(), 0.0, np.zeros(len(poses)), itself
    for s in (1.0, -1.0):
        L = np.full(len(poses), float(min_length))
        q = p - s * L[:, None] * h
        inside = np.hypot(q[:, 0], q[:, 1]) < R
        # |pose - s L h| = R  ->  the larger root (as the scalar code).
        ph = s * (p[:, 0] * h[:, 0] + p[:, 1] * h[:, 1])
        root = ph + np.sqrt(np.maximum(ph**2 + R**2 - d**2, 0.0))
        L = np.where(inside, np.maximum(L, root), L)
        # Footprint.clearance broadcasts over arrays (it is annotated for scalars).
        stretch, offset = cast(float, L), cast(float, -s * L / 2)
        ok = fp.clearance(poses, extra_length=stretch, offset=offset) >= 0.0
        yield p - s * L[:, None] * h, s, L, ok & ~itself


def path_times(station: Station, start: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Time (s) of :func:`optimization.navigation.plan_path` from one start to many goals.

    Args:
        station: The station (base limits, footprint, table).
        start: Base pose (x, y, theta) in W, shape (3,).
        goals: Base poses (x, y, theta) in W, shape (N, 3).

    Returns:
        Times (s), shape (N,); +inf where the goal is blocked or no path exists.
    """
    sc = station.scenario
    v, w = sc.base.v_max, sc.base.omega_max
    fp = Footprint.of(station)
    R = fp.safe_radius
    start = np.asarray(start, float)
    goals = np.asarray(goals, float).reshape(-1, 3)
    best = np.full(len(goals), np.inf)
    if len(goals) == 0:
        return best
    # Departures: straight legs along the start heading out of the safety circle.
    departures = [(D[0], L[0]) for D, _, L, ok in _approaches(fp, start[None], R, 0.0) if ok[0]]
    approaches = list(_approaches(fp, goals, R, sc.navigation.final_approach))
    for D, L_d in departures:
        T_dep = L_d / v if L_d > 0 else 0.0
        for P, _, L_a, ok_a in approaches:
            if not ok_a.any():
                continue
            T_app = np.where(L_a > 0, L_a / v, 0.0)
            for pieces, ok_p in circle_path_options(D, P, R):
                ok = ok_a & ok_p
                if not ok.any():
                    continue
                for direction in (1.0, -1.0):
                    # Turn before every piece, drive it, turn to the goal heading, approach.
                    T = T_dep + T_app
                    heading = start[2]
                    for kind, h, length, curv in pieces:
                        travel = h if direction > 0 else h + np.pi
                        T = T + np.abs(wrap_angle(travel - heading)) / w
                        speed = v if kind == "line" else min(v, w / abs(curv))
                        T = T + np.abs(length) / speed
                        heading = travel + (curv * length if kind == "arc" else 0.0)
                    T = T + np.abs(wrap_angle(goals[:, 2] - heading)) / w
                    best = np.where(ok & (T < best), T, best)
    best[fp.clearance(goals) < 0] = np.inf
    return best


# -- a conservative arm-table clearance test in numpy -----------------------------------------


def _inscribed_balls(shape, k: int) -> list[tuple[np.ndarray, float]]:
    """Balls (centre (3,) in the geometry's frame, radius) inside a Drake shape: k along the
    axis of a capsule or cylinder or the longest axis of a box; a sphere is its own ball."""
    from pydrake.geometry import Box, Capsule, Cylinder, Sphere

    axis = 2
    if isinstance(shape, Sphere):
        return [(np.zeros(3), shape.radius())]
    if isinstance(shape, Capsule):
        r, half = shape.radius(), shape.length() / 2
    elif isinstance(shape, Cylinder):
        r = min(shape.radius(), shape.length() / 2)
        half = shape.length() / 2 - r
    elif isinstance(shape, Box):
        size = np.array([shape.width(), shape.depth(), shape.height()])
        axis = int(np.argmax(size))
        r = float(np.delete(size, axis).min() / 2)
        half = max(size[axis] / 2 - r, 0.0)
    else:
        return []
    ts = np.linspace(-half, half, k) if half > 0 else np.zeros(1)
    return [(np.eye(3)[axis] * t, r) for t in ts]


class TableClearance:
    """Whether arm configurations are certainly nearer than a margin to the table, in numpy.

    Every collision geometry of the arm and the gripper whose pair with the table is not
    filtered is represented by balls inside it (:func:`_inscribed_balls`), placed by forward
    kinematics of the plant's own joints (read from the plant at construction). A ball whose
    centre is nearer to the table cylinder than its radius plus the margin proves that its
    geometry is nearer than the margin, so the test never rejects a configuration that
    SceneGraph accepts (tested); what it does not reject is left to SceneGraph.

    Args:
        station: The station (the table must be one upright cylinder).
        balls_per_geometry: Balls along the axis of each capsule, cylinder or box.

    Raises:
        ValueError: a table of another shape, or an arm whose joints are not the six
            revolute joints of ``station.arm_q``.
    """

    def __init__(self, station: Station, balls_per_geometry: int = 5):
        from pydrake.geometry import Cylinder, Role

        plant, insp = station.plant, station.scene_graph.model_inspector()
        ctx = plant.CreateDefaultContext()
        table_body = plant.GetBodyByName("table", plant.GetModelInstanceByName("table"))
        table_geoms = insp.GetGeometries(
            plant.GetBodyFrameIdOrThrow(table_body.index()), Role.kProximity
        )
        if len(table_geoms) != 1 or not isinstance(insp.GetShape(table_geoms[0]), Cylinder):
            raise ValueError("TableClearance expects a table of one cylinder")
        table = table_geoms[0]
        X_WG = plant.EvalBodyPoseInWorld(ctx, table_body) @ insp.GetPoseInFrame(table)
        if not np.allclose(X_WG.rotation().matrix(), np.eye(3)):
            raise ValueError("TableClearance expects an upright table cylinder")
        self._table_centre = X_WG.translation()  # (3,) in W
        self._table_radius = insp.GetShape(table).radius()
        self._table_half = insp.GetShape(table).length() / 2

        arm = plant.GetModelInstanceByName("ur5e")
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(arm)]
        joints = sorted(
            (j for j in joints if j.type_name() == "revolute"), key=lambda j: j.position_start()
        )
        if [j.position_start() for j in joints] != list(station.arm_q):
            raise ValueError("TableClearance expects the six arm joints in the order of q")
        chain = [joints[0].parent_body()] + [j.child_body() for j in joints]
        # X_PC(q) = X_PF Rot(axis, q) X_MC = K0 + cos(q) Kc + sin(q) Ks (Rodrigues), per joint.
        self._joints = []
        for j in joints:
            X_PF = j.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix4()
            X_MC = j.frame_on_child().GetFixedPoseInBodyFrame().inverse().GetAsMatrix4()
            a = np.asarray(j.revolute_axis(), float)
            Z0, Zc, Zs = np.zeros((4, 4)), np.zeros((4, 4)), np.zeros((4, 4))
            Z0[:3, :3], Z0[3, 3] = np.outer(a, a), 1.0
            Zc[:3, :3] = np.eye(3) - np.outer(a, a)
            Zs[:3, :3] = [[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]
            self._joints.append(tuple(X_PF @ Z @ X_MC for Z in (Z0, Zc, Zs)))
        base = station.frames["base"]
        self._X_B_root = plant.CalcRelativeTransform(
            ctx, base, chain[0].body_frame()
        ).GetAsMatrix4()  # the arm's root body is welded to the base

        # Ball centres as one linear map of the chain's poses: p = X[:, :, :3, :] . W.
        ids = [b.index() for b in chain]
        columns, radii = [], []
        for model in ("ur5e", "gripper"):
            for b in plant.GetBodyIndices(plant.GetModelInstanceByName(model)):
                body = plant.get_body(b)
                geoms = [
                    g
                    for g in insp.GetGeometries(plant.GetBodyFrameIdOrThrow(b), Role.kProximity)
                    if not insp.CollisionFiltered(g, table)
                ]
                if not geoms:
                    continue
                link = next(
                    ids.index(w.index()) for w in plant.GetBodiesWeldedTo(body) if w.index() in ids
                )
                X_LB = plant.CalcRelativeTransform(ctx, chain[link].body_frame(), body.body_frame())
                for g in geoms:
                    X_LG = X_LB @ insp.GetPoseInFrame(g)
                    for c, r in _inscribed_balls(insp.GetShape(g), balls_per_geometry):
                        col = np.zeros(len(chain) * 4)
                        col[link * 4 : link * 4 + 3], col[link * 4 + 3] = X_LG @ c, 1.0
                        columns.append(col)
                        radii.append(r)
        self._W = np.array(columns).T  # (7 * 4, K)
        self._radii = np.array(radii)  # (K,)

    def link_poses(self, bases: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Poses in W of the arm's root body and its six links, shape (N, 7, 4, 4), for base
        poses (N, 3) and arm configurations (N, 6)."""
        X = planar_to_matrix(np.asarray(bases, float).reshape(-1, 3)) @ self._X_B_root
        q = np.asarray(q, float).reshape(-1, 6)
        out = [X]
        for k, (K0, Kc, Ks) in enumerate(self._joints):
            c, s = np.cos(q[:, k])[:, None, None], np.sin(q[:, k])[:, None, None]
            X = X @ (K0 + c * Kc + s * Ks)
            out.append(X)
        return np.stack(out, axis=1)

    def too_close(self, bases: np.ndarray, q: np.ndarray, margin: float) -> np.ndarray:
        """True where the configuration is certainly nearer than ``margin`` (m) to the table,
        penetration included, shape (N,), for base poses (N, 3) and arm configurations (N, 6).
        """
        X = self.link_poses(bases, q)[:, :, :3, :]  # (N, 7, 3, 4)
        n, links = X.shape[:2]
        p = X.transpose(0, 2, 1, 3).reshape(n, 3, links * 4) @ self._W  # (N, 3, K)
        p -= self._table_centre[:, None]
        # Distance of each centre to the solid cylinder (0 inside) against radius + margin.
        radial = np.maximum(np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2) - self._table_radius, 0.0)
        axial = np.maximum(np.abs(p[:, 2]) - self._table_half, 0.0)
        return (radial**2 + axial**2 < (self._radii + margin - 1e-6) ** 2).any(axis=1)


# -- the planner ------------------------------------------------------------------------------


@dc.dataclass
class Candidate:
    """A base pose with a pre-grasp configuration, and its MNMM objective.

    Attributes:
        base: Base pose (x, y, theta) in W, shape (3,).
        q: Pre-grasp arm configuration (rad), shape (6,), wrapped to (-pi, pi].
        grasp: Index of the grasp whose pre-grasp pose q reaches.
        objective: T_nav - w * manipulability(q) (s), T_nav the exact path time.
    """

    base: np.ndarray
    q: np.ndarray
    grasp: int
    objective: float


def _grid(n_xy: int, n_yaw: int) -> np.ndarray:
    """Offsets on [-1, 1]^3 (x, y, yaw), shape (n_xy^2 n_yaw, 3)."""
    a, b = np.linspace(-1.0, 1.0, n_xy), np.linspace(-1.0, 1.0, n_yaw)
    X, Y, Z = np.meshgrid(a, a, b, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])


class FastMnmm:
    """MNMM's seeds and program, solved in numpy (see the module docstring).

    Args:
        ctx: Planning context (station, IRM, IK-set solver).
        trust: Half widths (m, m, rad) of the trust region around a seed, shape (3,).
        grid: Points per axis (x and y, yaw) of the polish grid over the trust region.
        fine: Points per axis of each refinement grid, which spans half the previous grid's
            spacing each way around the best candidate so far.
        refinements: Refinement rounds of the polish.
        checks: Most SceneGraph clearance checks per seed and polish round.
    """

    def __init__(
        self,
        ctx: PlanningContext,
        trust: np.ndarray,
        grid: tuple[int, int] = (5, 5),
        fine: tuple[int, int] = (3, 3),
        refinements: int = 2,
        checks: int = 8,
    ):
        from pydrake.math import RigidTransform

        self.ctx = ctx
        st, irm = ctx.station, ctx.irm
        cfg = st.scenario.planners
        self.w = cfg.mnmm_manipulability_weight
        self.d_min = cfg.mnmm_min_distance
        self.trust = np.asarray(trust, float)
        self.refinements, self.checks = refinements, checks
        self._grid, self._fine = _grid(*grid), _grid(*fine)
        self.checker = CollisionChecker(st)
        try:
            self.table: TableClearance | None = TableClearance(st)
        except ValueError:  # another table: SceneGraph alone decides (slower, same plans)
            self.table = None
        # IRM cells share their positions over the yaws: the screen works per position.
        self._xy, self._cell_pos = np.unique(irm.poses[:, :2], axis=0, return_inverse=True)
        self._cell_pos = self._cell_pos.ravel()  # (M,) position of each cell
        self._bonus = self.w * irm.best_manipulability  # (M,)
        back = RigidTransform(np.array([0.0, 0.0, -cfg.mnmm_pregrasp_offset]))
        X_GF = st.X_FT.inverse()
        # Flange poses in O of every grasp and of its pre-grasp pose, shape (G, 4, 4).
        self._X_OF = np.stack([(X @ X_GF).GetAsMatrix4() for X in st.X_OG])
        self._X_OF_pre = np.stack([(X @ back @ X_GF).GetAsMatrix4() for X in st.X_OG])
        self._X_BA = st.X_BA.GetAsMatrix4()
        self._X_WTop = st.X_WTop.GetAsMatrix4()
        self._grasp_order: dict[int, list[int]] = {}

    # -- seeds ----------------------------------------------------------------------------------
    def screen(self, start: np.ndarray, object_estimate: np.ndarray) -> np.ndarray:
        """The reference's screening score of every IRM cell, shape (M,): turn-drive-turn time
        from the start minus the cell's manipulability bonus, computed in the object frame
        (where distances and turns are those in W)."""
        sc = self.ctx.station.scenario
        v, om = sc.base.v_max, sc.base.omega_max
        s = relative(np.asarray(object_estimate, float), np.asarray(start, float))
        dx, dy = self._xy[:, 0] - s[0], self._xy[:, 1] - s[1]
        dist = np.hypot(dx, dy)
        heading = np.where(dist > 1e-12, np.arctan2(dy, dx), s[2])
        turn1 = wrap_angle(heading - s[2])
        turn1 = np.where(np.abs(turn1) > np.pi / 2, wrap_angle(turn1 + np.pi), turn1)
        per_position = np.abs(turn1) / om + dist / v  # (P,)
        turn2 = wrap_angle(self.ctx.irm.poses[:, 2] - (s[2] + turn1)[self._cell_pos])
        return per_position[self._cell_pos] + np.abs(turn2) / om - self._bonus

    def seeds(self, start: np.ndarray, object_estimate: np.ndarray, n: int) -> list[Candidate]:
        """Up to ``n`` seeds, as the reference finds them: the screened cells in batches of
        200 (of the best 2000), each batch re-scored with the exact path time; in that order,
        each cell's first grasp (by its IRM manipulability) whose pre-grasp pose has a branch
        keeping d_min from everything, with the branch of largest manipulability."""
        irm, est = self.ctx.irm, np.asarray(object_estimate, float)
        screen = self.screen(start, est)
        top = min(len(screen), 2000)
        part = np.argpartition(screen, top - 1)[:top] if top < len(screen) else np.arange(top)
        order = part[np.argsort(screen[part], kind="stable")]
        out: list[Candidate] = []
        for lo in range(0, top, 200):
            idx = order[lo : lo + 200]
            bases = compose(est[None], irm.poses[idx])
            T = path_times(self.ctx.station, start, bases)
            fin = np.isfinite(T)
            idx, bases, T = idx[fin], bases[fin], T[fin]
            rank = np.argsort(T - self._bonus[idx], kind="stable")
            idx, bases, T = idx[rank], bases[rank], T[rank]
            pos, chunk = 0, 4  # cells whose branches are computed at once, growing
            while pos < len(idx):
                q, ok = self._pregrasp_branches(bases[pos : pos + chunk], est)
                for k in range(len(q)):
                    i = pos + k
                    seed = self._seed_of_cell(int(idx[i]), bases[i], float(T[i]), q[k], ok[k], est)
                    if seed is not None:
                        out.append(seed)
                        if len(out) >= n:
                            return out
                pos, chunk = pos + chunk, min(4 * chunk, 128)
        return out

    def _pregrasp_branches(
        self, bases: np.ndarray, est: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Analytic branches to every grasp's pre-grasp pose from base poses (N, 3): q
        (N, G, 8, 6) and ok (N, G, 8), whether the branch exists and passes the table test."""
        X_AW = np.linalg.inv(planar_to_matrix(bases) @ self._X_BA)  # (N, 4, 4)
        X_WF = self._X_WTop @ planar_to_matrix(est) @ self._X_OF_pre  # (G, 4, 4)
        n, G = len(bases), len(X_WF)
        q, ok = analytic_ik((X_AW[:, None] @ X_WF[None]).reshape(-1, 4, 4))
        q, ok = q.reshape(n, G, 8, 6), ok.reshape(n, G, 8)
        nz = np.nonzero(ok)
        near = self._too_close(bases[nz[0]], q[nz])
        ok[tuple(i[near] for i in nz)] = False
        return q, ok

    def _seed_of_cell(
        self, i: int, base: np.ndarray, T: float, q: np.ndarray, ok: np.ndarray, est: np.ndarray
    ) -> Candidate | None:
        """Cell i's seed from its pre-grasp branches q (G, 8, 6), ok (G, 8), or None."""
        for g in self._grasp_order_of(i):
            qs = q[g][ok[g]]
            if len(qs) == 0:
                continue
            m = ur_manipulability(qs)
            for k in np.argsort(-m, kind="stable"):
                if self._clear(base, qs[k], est):
                    return Candidate(base.copy(), qs[k].copy(), g, T - self.w * float(m[k]))
        return None

    def _grasp_order_of(self, i: int) -> list[int]:
        """Grasps of cell i in order of their best IRM solution's manipulability."""
        order = self._grasp_order.get(i)
        if order is None:
            sols, grasps = self.ctx.irm.cell_solutions(i)
            ranked = grasps[np.argsort(-ur_manipulability(sols), kind="stable")]
            order = self._grasp_order[i] = list(dict.fromkeys(int(g) for g in ranked))
        return order

    def _too_close(self, bases: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The table test (:class:`TableClearance`) of configurations, shape (N,)."""
        if self.table is None:
            return np.zeros(len(bases), bool)
        return self.table.too_close(bases, q, self.d_min)

    def _clear(self, base: np.ndarray, q: np.ndarray, est: np.ndarray) -> bool:
        """Whether the configuration keeps d_min from everything (SceneGraph)."""
        self.checker.set_positions(self.ctx.station.full_q(base, q, est))
        return self.checker.minimum_distance(self.d_min) >= self.d_min

    # -- polish ---------------------------------------------------------------------------------
    def polish(
        self, start: np.ndarray, object_estimate: np.ndarray, seeds: list[Candidate]
    ) -> list[Candidate]:
        """Candidates of the seeds' trust regions, the seeds included, each keeping d_min from
        everything: the best of the grid, then of ``refinements`` finer grids around each
        seed's best so far (all seeds in one batch)."""
        est = np.asarray(object_estimate, float)
        found = list(seeds)
        if not seeds:
            return found
        base0 = np.array([c.base for c in seeds])  # (S, 3)
        grasps = [c.grasp for c in seeds]
        best = list(seeds)
        centres, points = np.zeros_like(base0), self._grid  # on [-1, 1]^3
        X_WF = self._X_WTop @ planar_to_matrix(est) @ self._X_OF_pre[grasps]  # (S, 4, 4)
        for _ in range(self.refinements + 1):
            bases = base0[:, None] + np.clip(centres[:, None] + points[None], -1, 1) * self.trust
            S, P = bases.shape[:2]
            T = path_times(self.ctx.station, start, bases.reshape(-1, 3)).reshape(S, P)
            X_AW = np.linalg.inv(planar_to_matrix(bases.reshape(-1, 3)) @ self._X_BA)
            q, valid = analytic_ik((X_AW.reshape(S, P, 4, 4) @ X_WF[:, None]).reshape(-1, 4, 4))
            q, valid = q.reshape(S, P, 8, 6), valid.reshape(S, P, 8)
            m = ur_manipulability(np.where(valid[..., None], q, 0.0))
            obj = np.where(valid & np.isfinite(T)[..., None], T[..., None] - self.w * m, np.inf)
            for k, c in enumerate(self._first_clear(obj, q, bases, grasps, best, est)):
                if c is not None:
                    best[k] = c
                    found.append(c)
                    centres[k] = (c.base - base0[k]) / self.trust
            spacing = np.array(
                [np.ptp(points[:, i]) / max(len(np.unique(points[:, i])) - 1, 1) for i in range(3)]
            )
            points = self._fine * spacing / 2
        return found

    def _first_clear(
        self,
        obj: np.ndarray,
        q: np.ndarray,
        bases: np.ndarray,
        grasps: list[int],
        incumbents: list[Candidate],
        est: np.ndarray,
    ) -> list[Candidate | None]:
        """For each seed k, in order of objective obj[k] (P, 8), the first branch q[k] (P, 8, 6)
        at bases[k] (P, 3) that beats the incumbent, passes the table test and keeps d_min in
        SceneGraph; None if none within ``checks`` SceneGraph checks. The table test runs on
        growing groups of every seed's next candidates at once."""
        order = []
        for k in range(len(obj)):
            flat = np.argsort(obj[k], axis=None, kind="stable")
            order.append(flat[: np.searchsorted(obj[k].ravel()[flat], incumbents[k].objective)])
        out: list[Candidate | None] = [None] * len(obj)
        checks = np.zeros(len(obj), int)
        lo, group = 0, 16
        active = [k for k in range(len(obj)) if len(order[k])]
        while active:
            parts = [np.divmod(order[k][lo : lo + group], 8) for k in active]
            ks = np.repeat(active, [len(n) for n, _ in parts])
            ns = np.concatenate([n for n, _ in parts])
            bs = np.concatenate([b for _, b in parts])
            near = self._too_close(bases[ks, ns], q[ks, ns, bs])
            for k, i, j in zip(ks[~near], ns[~near], bs[~near]):
                if out[k] is not None or checks[k] >= self.checks:
                    continue
                checks[k] += 1
                if self._clear(bases[k, i], q[k, i, j], est):
                    out[k] = Candidate(
                        bases[k, i].copy(), q[k, i, j].copy(), grasps[k], float(obj[k, i, j])
                    )
            lo, group = lo + group, 4 * group
            active = [
                k
                for k in active
                if out[k] is None and checks[k] < self.checks and lo < len(order[k])
            ]
        return out

    def ik_nonempty(self, base: np.ndarray, estimates: np.ndarray) -> Iterator[bool]:
        """Whether |IK| > 0 at one base pose (3,) for each object pose of estimates (E, 3),
        lazily: the test of :class:`drake_mm.ik_set.IkSetSolver` (a branch within the joint
        limits and free of collisions), stopping at the first accepted branch."""
        st = self.ctx.station
        X_AW = np.linalg.inv(planar_to_matrix(base) @ self._X_BA)
        X_WF = self._X_WTop @ planar_to_matrix(estimates)[:, None] @ self._X_OF[None]  # (E,G,4,4)
        q, ok = analytic_ik((X_AW @ X_WF).reshape(-1, 4, 4))
        q, ok = q.reshape(len(estimates), -1, 6), ok.reshape(len(estimates), -1)
        in_limits = np.all((q >= st.arm_lower) & (q <= st.arm_upper), axis=-1)
        for e, est in enumerate(estimates):
            self.checker.set_positions(st.full_q(base, np.zeros(6), est))
            free = False
            for qb in q[e][ok[e] & in_limits[e]]:
                self.checker.set_arm(qb)
                if not self.checker.in_collision():
                    free = True
                    break
            yield free

    def estimate_shifts(self, start: np.ndarray, object_estimate: np.ndarray) -> np.ndarray:
        """The object estimate moved by one standard deviation of the scenario's noise model
        at its distance from the start, along x, y and yaw either way, shape (6, 3)."""
        d = np.hypot(*(np.asarray(object_estimate)[:2] - np.asarray(start)[:2]))
        s_xy, s_yaw = PoseNoiseModel.from_config(self.ctx.station.scenario.noise).sigmas(d)
        sigma = np.diag([float(s_xy), float(s_xy), float(s_yaw)])
        return np.asarray(object_estimate, float) + np.vstack([sigma, -sigma])

    # -- plan -----------------------------------------------------------------------------------
    def plan(
        self, start: np.ndarray, object_estimate: np.ndarray, n_seeds: int
    ) -> tuple[Candidate, int] | None:
        """The best candidate over ``n_seeds`` seeds and their trust regions whose IK set is
        non-empty for the estimate and stays so when the estimate moves by one standard
        deviation of the scenario's noise (:meth:`estimate_shifts`), and its |IK| for the
        estimate; the best with a non-empty IK set when none stays so; None without one.

        The exact optimum of the objective tends to sit on the edge of the region with a
        non-empty IK set, where the fresh estimate on arrival (or the true pose) finds none
        and the executor re-plans; the seeds (IRM cells) and the reference's solutions are
        mostly inside it."""
        est = np.asarray(object_estimate, float)
        ranked = sorted(self.polish(start, est, self.seeds(start, est, n_seeds)), key=_objective)
        shifted = self.estimate_shifts(start, est)
        fallback: tuple[Candidate, int] | None = None
        for c in ranked:
            robust = all(self.ik_nonempty(c.base, shifted))
            if robust or fallback is None:
                count = self.ctx.solver.compute(c.base, est, reasons=False).count
                if count > 0 and robust:
                    return c, count
                if count > 0:
                    fallback = (c, count)
        return fallback


def _objective(c: Candidate) -> float:
    return c.objective

"""MNMM — minimum navigation cost & maximum manipulability (after Reister et al., adapted to a
single object): a Drake MathematicalProgram over the base pose and the pre-grasp arm
configuration, seeded from the IRM. The arm adopts the pre-grasp configuration while the base
drives.

Program (one per seed, solved by SNOPT through ``InverseKinematics``):
    minimise    T_nav(x_base) - w * manipulability(q_arm)
    subject to  TCP(x_base, q_arm) = pre-grasp pose (position and orientation),
                all SceneGraph pairs >= d_min apart, joint limits,
                x_base within a trust region around the seed, the object at its estimate,
where T_nav is the closed-form path time linearised at the seed (exact inside the trust region
to first order) and the manipulability is UR's closed-form |det J| (equal to Drake's Yoshikawa
measure, see the tests). The pre-grasp pose is the grasp pose moved back by
``planners.mnmm_pregrasp_offset`` along the approach direction.

Two solvers of the same problem, comparable in one process (``MnmmPlanner(ctx, fast=...)``,
or in the evaluation through the scenario key ``planners.mnmm_solver: fast | snopt``):

* ``fast=True`` (the default, what the registered method ``mnmm`` runs; ~30 ms a plan on a
  shared 2-core machine, about 10x faster than the reference, see ``benchmarks/run_all.py
  --only mnmm``): the reference's seeds, found with numpy, and the program over each seed's
  trust region solved by enumeration with the exact path time where the program linearises
  it; of the candidates (the seeds included) the best whose IK set survives one standard
  deviation of the noise model on the estimate. See :mod:`optimization.planners.mnmm_fast`.
* ``fast=False``: the reference, one SNOPT program per seed (~300-500 ms a plan), kept for the
  benchmarks and for ``tests/test_mnmm_fast.py``, which compares the two on the same scenes.
"""

import dataclasses as dc

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import MathematicalProgram, Solve

from drake_mm.collision import CollisionChecker
from drake_mm.se2 import planar_to_matrix
from drake_mm.ur_kinematics import analytic_ik, ur_manipulability, wrap_to_pi
from optimization.navigation import plan_path
from optimization.planners.base import Plan, PlanningContext, Timer, rtr_time
from optimization.planners.mnmm_fast import FastMnmm

TRUST_XY = 0.10
TRUST_YAW = 0.25


@dc.dataclass
class MnmmProgram:
    """A built (not yet solved) MNMM program, for inspection in tests."""

    prog: MathematicalProgram
    q: np.ndarray
    initial_guess: np.ndarray
    X_WT_pregrasp: RigidTransform
    grasp: int


class MnmmPlanner:
    """MNMM.

    Args:
        ctx: Planning context.
        fast: Solve with the vectorised fast path instead of the reference SNOPT programs
            (see the module docstring); None (default): as the scenario's
            ``planners.mnmm_solver`` says (``fast`` unless changed).
    """

    name = "mnmm"

    def __init__(self, ctx: PlanningContext, fast: bool | None = None):
        self.ctx = ctx
        st = ctx.station
        if fast is None:
            fast = st.scenario.planners.mnmm_solver == "fast"
        self.fast = fast
        self._context = st.diagram.CreateDefaultContext()
        self._plant_context = st.plant.GetMyMutableContextFromRoot(self._context)
        self._checker = CollisionChecker(st)
        self.fast_path = FastMnmm(ctx, np.array([TRUST_XY, TRUST_XY, TRUST_YAW])) if fast else None

    # -- program --------------------------------------------------------------------------------
    def pregrasp_pose(self, object_pose: np.ndarray, grasp: int) -> RigidTransform:
        """X_WT of the pre-grasp TCP pose for a grasp of an object at planar pose (x, y, yaw)."""
        st = self.ctx.station
        X_WO = RigidTransform(st.X_WTop.GetAsMatrix4() @ planar_to_matrix(object_pose))
        d = st.scenario.planners.mnmm_pregrasp_offset
        return X_WO @ st.X_OG[grasp] @ RigidTransform(np.array([0.0, 0.0, -d]))

    def build_program(
        self,
        start: np.ndarray,
        object_estimate: np.ndarray,
        seed_base: np.ndarray,
        seed_q: np.ndarray,
        grasp: int,
    ) -> MnmmProgram:
        """The MNMM program for one IRM seed (base pose, arm solution of ``grasp``)."""
        st = self.ctx.station
        sc = st.scenario
        f = st.frames
        X = self.pregrasp_pose(object_estimate, grasp)
        ik = InverseKinematics(st.plant, self._plant_context, with_joint_limits=True)
        q = ik.q()
        ik.AddPositionConstraint(
            f["tcp"], np.zeros(3), f["world"], X.translation() - 1e-5, X.translation() + 1e-5
        )
        ik.AddOrientationConstraint(
            f["world"], X.rotation(), f["tcp"], RigidTransform().rotation(), 1e-4
        )
        d_min = sc.planners.mnmm_min_distance
        ik.AddMinimumDistanceLowerBoundConstraint(d_min, d_min + 0.05)
        prog = ik.get_mutable_prog()
        for k, value in zip(st.object_q, object_estimate):
            prog.AddBoundingBoxConstraint(value, value, q[k])
        lo = seed_base - np.array([TRUST_XY, TRUST_XY, TRUST_YAW])
        hi = seed_base + np.array([TRUST_XY, TRUST_XY, TRUST_YAW])
        prog.AddBoundingBoxConstraint(lo, hi, q[st.base_q])
        # Navigation time, linearised at the seed by central differences of the exact path time.
        grad = np.zeros(3)
        for i, e in enumerate(np.diag([0.01, 0.01, 0.02])):
            tp = plan_path(st, start, seed_base + e).time
            tm = plan_path(st, start, seed_base - e).time
            grad[i] = (tp - tm) / (2 * e[i]) if np.isfinite(tp) and np.isfinite(tm) else 0.0
        prog.AddLinearCost(grad, 0.0, q[st.base_q])
        w = sc.planners.mnmm_manipulability_weight
        prog.AddCost(lambda qa: -w * ur_manipulability(qa), q[st.arm_q])
        guess = st.full_q(seed_base, seed_q, object_estimate)
        return MnmmProgram(prog, q, guess, X, grasp)

    # -- planning -------------------------------------------------------------------------------
    def _analytic_pregrasp(
        self, base: np.ndarray, X: RigidTransform, object_pose: np.ndarray
    ) -> np.ndarray | None:
        """Best-manipulability collision-free analytic branch reaching the pre-grasp pose."""
        st = self.ctx.station
        X_WA = planar_to_matrix(base) @ st.X_BA.GetAsMatrix4()
        X_AF = np.linalg.inv(X_WA) @ X.GetAsMatrix4() @ st.X_FT.inverse().GetAsMatrix4()
        qs, valid = analytic_ik(X_AF)
        d_min = st.scenario.planners.mnmm_min_distance
        best, best_m = None, -1.0
        for qb in qs[valid]:
            self._checker.set_positions(st.full_q(base, qb, object_pose))
            if self._checker.minimum_distance(0.1) >= d_min and ur_manipulability(qb) > best_m:
                best, best_m = qb, float(ur_manipulability(qb))
        return best

    def plan(self, start: np.ndarray, object_estimate: np.ndarray) -> Plan | None:
        """A plan from the start pose for an object estimate (both (x, y, theta) in W), or None
        when no seed has a feasible pre-grasp pose."""
        if self.fast_path is not None:
            return self._plan_fast(
                self.fast_path, np.asarray(start, float), np.asarray(object_estimate, float)
            )
        return self._plan_reference(start, object_estimate)

    def _plan_fast(
        self, fast: FastMnmm, start: np.ndarray, object_estimate: np.ndarray
    ) -> Plan | None:
        st = self.ctx.station
        w = st.scenario.planners.mnmm_manipulability_weight
        with Timer() as t:
            found = fast.plan(start, object_estimate, st.scenario.planners.mnmm_seeds)
            if found is None:
                return None
            c, count = found
            path = plan_path(st, start, c.base)
            obj = path.time - w * float(ur_manipulability(c.q))
        return Plan(self.name, c.base, path, c.q, count, obj, t.seconds)

    def _plan_reference(self, start: np.ndarray, object_estimate: np.ndarray) -> Plan | None:
        st, irm = self.ctx.station, self.ctx.irm
        sc = st.scenario
        w = sc.planners.mnmm_manipulability_weight
        with Timer() as t:
            cand = irm.to_world(object_estimate)
            bonus = w * irm.best_manipulability
            screen = rtr_time(start, cand, sc.base.v_max, sc.base.omega_max) - bonus
            # Rank the screened cells by exact objective and keep the best few as seeds.
            order = np.argsort(screen)
            best: Plan | None = None
            seeds = 0
            # Screened cells in batches of 200, re-scored with the exact path time; stop once
            # enough seeds (cells with a feasible pre-grasp pose) were solved.
            for lo in range(0, min(len(order), 2000), 200):
                scored = []
                for i in order[lo : lo + 200]:
                    T = plan_path(st, start, cand[i]).time
                    if np.isfinite(T):
                        scored.append((T - bonus[i], int(i)))
                scored.sort()
                for _, i in scored:
                    if seeds >= sc.planners.mnmm_seeds:
                        break
                    seed = self._seed_of_cell(i, cand[i], object_estimate)
                    if seed is None:  # no grasp of this cell has a feasible pre-grasp pose
                        continue
                    seeds += 1
                    q_seed, g = seed
                    plan = self._solve_seed(start, object_estimate, cand[i], q_seed, g)
                    if plan is not None and (best is None or plan.objective < best.objective):
                        best = plan
                if seeds >= sc.planners.mnmm_seeds:
                    break
        if best is not None:
            best.compute_s = t.seconds
        return best

    def _seed_of_cell(
        self, i: int, base: np.ndarray, object_estimate: np.ndarray
    ) -> tuple[np.ndarray, int] | None:
        """(pre-grasp configuration, grasp) for an IRM cell: its grasps in order of their best
        manipulability, the first whose pre-grasp pose has a collision-free analytic branch."""
        sols, grasps = self.ctx.irm.cell_solutions(i)
        m = ur_manipulability(sols)
        tried = set()
        for k in np.argsort(-m):
            g = int(grasps[k])
            if g in tried:
                continue
            tried.add(g)
            q = self._analytic_pregrasp(
                base, self.pregrasp_pose(object_estimate, g), object_estimate
            )
            if q is not None:
                return q, g
        return None

    def _solve_seed(self, start, object_estimate, seed_base, seed_q, grasp) -> Plan | None:
        """Solves the program from one seed; the program's optimum is used when it verifies
        (IK set non-empty at its base pose, reachable path), else the seed itself (whose
        pre-grasp branch and IRM cell are feasible)."""
        st = self.ctx.station
        w = st.scenario.planners.mnmm_manipulability_weight
        built = self.build_program(start, object_estimate, seed_base, seed_q, grasp)
        result = Solve(built.prog, built.initial_guess)
        options = []
        if result.is_success():
            sol = result.GetSolution(built.q)
            options.append((sol[st.base_q], wrap_to_pi(sol[st.arm_q])))
        options.append((np.asarray(seed_base, float), np.asarray(seed_q, float)))
        for base, q_pre in options:
            ik = self.ctx.solver.compute(base, object_estimate, reasons=False)
            if ik.count == 0:
                continue
            path = plan_path(st, start, base)
            if not np.isfinite(path.time):
                continue
            obj = path.time - w * float(ur_manipulability(q_pre))
            return Plan(self.name, np.asarray(base, float), path, q_pre, ik.count, obj)
        return None

"""IK sets: analytic + SceneGraph path against the Drake InverseKinematics/SNOPT program, the
grasp definitions (recomputed here from the scenario, not from the product) and collisions."""

import math

import numpy as np
import pytest

from drake_mm.ik_set import IkSetSolver, drake_program_ik_set

TABLE_HEIGHT = 0.72
TCP_OFFSET = 0.15  # gripper.urdf: TCP 0.15 m beyond the flange along z_F
N_POSES = 100
#: The first N_PROGRAM of them are also solved by the Drake program in the default suite (~2 s
#: per pose); ``test_program_and_analytic_sizes_agree_on_many_poses`` (slow) compares 150 more.
N_PROGRAM = 40


@pytest.fixture(scope="module")
def solver(station):
    return IkSetSolver(station)


def near_table_poses(n=N_POSES, seed=7):
    """Base poses 0.8-1.3 m from the object (table centre), facing it +-0.6 rad; object yaws."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.8, 1.3, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    delta = rng.uniform(-0.6, 0.6, n)
    yaw = rng.uniform(-np.pi, np.pi, n)
    base = np.stack([r * np.cos(phi), r * np.sin(phi), phi + np.pi + delta], axis=1)
    obj = np.stack([np.zeros(n), np.zeros(n), yaw], axis=1)
    return list(zip(base, obj))


@pytest.fixture(scope="module")
def analytic_sets(solver):
    return [solver.compute(b, o) for b, o in near_table_poses()]


@pytest.fixture(scope="module")
def program_sets(station, solver):
    # The slow part (~0.7 s per base pose).
    poses = near_table_poses()[:N_PROGRAM]
    return [drake_program_ik_set(station, b, o, solver=solver) for b, o in poses]


def expected_X_WG(grasp, object_pose):
    """TCP pose of a grasp in W, from the scenario's grasp definition and the scene geometry."""
    x, y, yaw = object_pose
    c, s = math.cos(yaw), math.sin(yaw)
    R_WO = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    z = np.asarray(grasp.approach, float)
    yv = np.asarray(grasp.closing, float)
    z, yv = z / np.linalg.norm(z), yv / np.linalg.norm(yv)
    X = np.eye(4)
    X[:3, :3] = R_WO @ np.column_stack([np.cross(yv, z), yv, z])
    X[:3, 3] = np.array([x, y, TABLE_HEIGHT]) + R_WO @ np.asarray(grasp.p_OG, float)
    return X


def rotation_angle(R):
    return math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2)))


def categories(reason):
    """Categories named in a "collision: cat (a vs b); cat (a vs b)" reason."""
    body = reason.split(":", 1)[1]
    return {part.strip().split(" ")[0] for part in body.split(";")}


def _sizes_agree(analytic_sets, program_sets, min_nonempty):
    a = np.array([s.count for s in analytic_sets])
    p = np.array([s.count for s in program_sets])
    assert (a > 0).sum() >= min_nonempty  # the sample is not trivially all-empty
    agree = a == p
    bad = [(i, a[i], p[i]) for i in np.flatnonzero(~agree)]
    # At most one pose in 100 (and at least one allowed) may differ: a branch on the edge of a
    # joint or collision margin. The same one-in-a-hundred allowance as before the split.
    assert agree.sum() >= len(a) - max(1, len(a) // 100), f"(pose, analytic, program): {bad}"


def test_program_and_analytic_sizes_agree(analytic_sets, program_sets):
    _sizes_agree(analytic_sets[:N_PROGRAM], program_sets, min_nonempty=8)


@pytest.mark.slow
def test_program_and_analytic_sizes_agree_on_many_poses(station, solver):
    poses = near_table_poses(150, seed=11)
    analytic = [solver.compute(b, o) for b, o in poses]
    program = [drake_program_ik_set(station, b, o, solver=solver) for b, o in poses]
    _sizes_agree(analytic, program, min_nonempty=30)


def test_every_analytic_solution_is_found_by_the_program(analytic_sets, program_sets):
    # The program seeds at every analytic branch, so each accepted one must come back (within
    # 1e-2 rad: near a wrist singularity the orientation tolerance lets q4/q6 drift ~1e-3;
    # distinct branches are much farther apart).
    for sa, sp in zip(analytic_sets, program_sets):
        for ga, gp in zip(sa.grasps, sp.grasps):
            for q in ga.solutions:
                d = (
                    np.abs(np.mod(gp.solutions - q + np.pi, 2 * np.pi) - np.pi).max(axis=1)
                    if len(gp.solutions)
                    else np.array([np.inf])
                )
                assert d.min() < 1e-2


def test_program_solutions_respect_their_constraints(station, kin, checker, program_sets):
    tol = station.scenario.ik
    bad = []
    for i, s in enumerate(program_sets):
        for g in s.grasps:
            for q in g.solutions:
                X = kin.fk(s.base_pose, q).X_WF
                pos = np.linalg.norm(X[:3, 3] - g.X_WF[:3, 3])
                ang = rotation_angle(X[:3, :3].T @ g.X_WF[:3, :3])
                checker.set_positions(station.full_q(s.base_pose, q, s.object_pose))
                # 10x slack over the configured tolerances for solver feasibility.
                if (
                    pos > 10 * math.sqrt(3) * tol.position_tolerance
                    or ang > 10 * tol.orientation_tolerance
                    or checker.in_collision()
                ):
                    bad.append((i, g.name, pos, ang, checker.in_collision()))
    assert not bad, f"{len(bad)} violations: {bad}"


def test_accepted_solutions_reach_their_grasp_collision_free(station, kin, checker, analytic_sets):
    grasps = station.scenario.grasps
    n_solutions = 0
    for s in analytic_sets:
        assert len(s.grasps) == len(grasps)
        assert s.count == sum(len(g.solutions) for g in s.grasps) == len(s.all_solutions())
        for grasp, g in zip(grasps, s.grasps):
            assert g.name == grasp.name
            X_WG = expected_X_WG(grasp, s.object_pose)
            # The flange target is the grasp TCP pose pulled back by the TCP offset along z_G.
            X_WF_expected = X_WG.copy()
            X_WF_expected[:3, 3] -= TCP_OFFSET * X_WG[:3, 2]
            np.testing.assert_allclose(g.X_WF, X_WF_expected, rtol=0, atol=1e-12)
            for q in g.solutions:
                n_solutions += 1
                assert ((q > -np.pi) & (q <= np.pi)).all()
                fk = kin.fk(s.base_pose, q)
                np.testing.assert_allclose(fk.X_WF, g.X_WF, rtol=0, atol=1e-9)
                np.testing.assert_allclose(fk.X_WT, X_WG, rtol=0, atol=1e-9)
                checker.set_positions(station.full_q(s.base_pose, q, s.object_pose))
                assert not checker.in_collision(), checker.contacts()
            # Accepted solutions are distinct beyond the duplicate tolerance.
            sol = g.solutions
            if len(sol) > 1:
                d = np.abs(np.mod(sol[:, None] - sol[None] + np.pi, 2 * np.pi) - np.pi).max(-1)
                d[np.diag_indices(len(sol))] = np.inf
                assert d.min() > station.scenario.ik.duplicate_tolerance
    assert n_solutions > 50


def test_rejected_branches_really_collide(station, kin, checker, analytic_sets):
    n_rejected = 0
    for s in analytic_sets:
        for g in s.grasps:
            for r in g.rejected:
                # Every branch exists kinematically: it reaches the flange target.
                np.testing.assert_allclose(kin.fk(s.base_pose, r.q).X_WF, g.X_WF, rtol=0, atol=1e-9)
                if r.reason == "joint limits":
                    assert ((r.q < station.arm_lower) | (r.q > station.arm_upper)).any()
                    continue
                assert r.reason.startswith("collision: ")
                n_rejected += 1
                checker.set_positions(station.full_q(s.base_pose, r.q, s.object_pose))
                assert checker.in_collision()
                assert categories(r.reason) == {c.category for c in checker.contacts()}
    assert n_rejected > 100


def test_base_overlapping_table_gives_empty_set_for_base_table(station, solver):
    # Base at (-0.6, 0) facing the table: its front face is at x = -0.15, 0.275 m inside the
    # table (radius 0.425). The object is 0.3 m (horizontally) from the arm base at x = -0.3,
    # well within reach, so branches exist, but every one collides at least through the base.
    base = (-0.6, 0.0, 0.0)
    s = solver.compute(base)
    assert s.count == 0
    reasons = [r.reason for g in s.grasps for r in g.rejected]
    assert reasons
    assert all("base-table" in r for r in reasons)
    assert drake_program_ik_set(station, base, solver=solver).count == 0


def test_far_pose_gives_empty_set(station, solver):
    # Arm base 2.7 m from the object: beyond the UR5e's ~0.85 m reach (+0.15 m TCP), so no
    # branch exists at all.
    base = (3.0, 0.0, math.pi)
    s = solver.compute(base)
    assert s.count == 0
    assert all(len(g.rejected) == 0 and len(g.solutions) == 0 for g in s.grasps)
    assert drake_program_ik_set(station, base, solver=solver).count == 0
    assert s.to_json()["ik_count"] == 0


def test_reachable_is_necessary_for_a_non_empty_set_and_batched_like_one_by_one(solver):
    """The vectorised prefilter: wherever a pose's IK set is non-empty (the analytic + SceneGraph
    path), ``reachable`` says so; it says False only where the set is empty; and the batch of
    poses equals the poses one at a time. Poses from 0.4 to 1.8 m, so both answers occur."""
    rng = np.random.default_rng(11)
    n = 200
    r, phi = rng.uniform(0.4, 1.8, n), rng.uniform(-np.pi, np.pi, n)
    base = np.stack([r * np.cos(phi), r * np.sin(phi), phi + np.pi + rng.uniform(-1, 1, n)], 1)
    obj = (0.05, -0.03, 0.7)
    batch = solver.reachable(base, obj)
    counts = np.array([solver.count(b, obj) for b in base])
    assert np.all(batch[counts > 0])  # necessary
    assert 10 < batch.sum() < n and (counts > 0).sum() > 10
    # Exactly: some branch is accepted or rejected for a collision (not for the joint limits).
    exact = []
    for b in base:
        ik = solver.compute(b, obj)
        exact.append(
            ik.count > 0
            or any(rj.reason.startswith("collision") for g in ik.grasps for rj in g.rejected)
        )
    np.testing.assert_array_equal(batch, exact)
    single = np.array([solver.reachable(b[None], obj)[0] for b in base])
    np.testing.assert_array_equal(batch, single)


def test_any_solution_is_whether_the_full_ik_set_is_non_empty():
    """The execution rules' shortcut (stop at the first collision-free branch) answers what the
    full IK set answers, on base poses all around the table (in and out of reach)."""
    from drake_mm.config import Scenario
    from drake_mm.ik_set import IkSetSolver
    from drake_mm.station import make_station

    solver = IkSetSolver(make_station(Scenario()))
    rng = np.random.default_rng(7)
    answers = set()
    ranges = ((0.6, 1.5), (-np.pi, np.pi), (-1.0, 1.0), (-np.pi, np.pi))
    for r, b, e, yaw in zip(*(rng.uniform(lo, hi, 60) for lo, hi in ranges)):
        base = (r * np.cos(b), r * np.sin(b), b + np.pi + e)
        obj = (0.05 * np.cos(yaw), -0.05 * np.sin(yaw), yaw)
        full = solver.compute(base, obj, reasons=False).count > 0
        assert solver.any_solution(base, obj) == full, (base, obj)
        answers.add(full)
    assert answers == {True, False}

"""MNMM's fast path against the reference SNOPT programs, and the parts it is built from.

The comparison runs both solvers of the MNMM program in one process on the same seeded scenes
and measures their plans with the project's own time model (episodes executed by
:class:`optimization.executor.Executor`: whole control steps of navigation plus the grasp
motion). Wall-clock times are never asserted here; ``benchmarks/run_all.py`` prints them.
"""

import numpy as np
import pytest

from drake_mm.collision import CollisionChecker
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import sample_scenes
from drake_mm.station import ARM_LINKS
from drake_mm.stepped import SteppedScene
from drake_mm.ur_kinematics import ur_manipulability
from optimization.executor import Executor
from optimization.navigation import plan_path
from optimization.planners import make_planner
from optimization.planners.mnmm import MnmmPlanner
from optimization.planners.mnmm_fast import TableClearance, path_times

N_SCENES = 30


# -- the parts ----------------------------------------------------------------------------------
def path_time_tolerance(station) -> float:
    """How far two correct float computations of one path time may differ (s).

    Both functions evaluate the same formulas, but numpy computes arrays and scalars with
    different kernels (SIMD ``arccos``/``arctan2``/``hypot``, chosen by the CPU), so they round
    differently, and one step amplifies a rounding error from ulps to ~sqrt(eps): the tangent
    angle ``a = arccos(R / d)`` of a departure or approach point that lies on the safety circle
    by construction (``d = R (1 + delta)``, |delta| <= 8 eps from the hypot, sqrt and products
    that place it). Near 1, ``arccos(1 - delta) ~ sqrt(2 delta)``, so the two angles differ by
    up to ``sqrt(16 eps) = 4 sqrt(eps)`` (6e-8 rad; one side may even clip to 0). An angle error
    enters the time through the turn onto the tangent and the turn off the arc (1 / omega_max
    each) and through the arc length (R / v, the arc being driven at v_max here), for each of
    the two tangent points. Everything else is ulp-level (~1e-14 s on a 60 s path). Seen: 5.7e-8 s
    on an Intel Xeon against an AMD EPYC; the bound is 2.1e-6 s, while a wrong formula is off by
    at least a control-scale amount (>= 1e-3 s)."""
    sc = station.scenario
    from optimization.navigation import Footprint

    R = Footprint.of(station).safe_radius
    v_arc = min(sc.base.v_max, sc.base.omega_max * R)
    per_angle = 4 * np.sqrt(np.finfo(float).eps)
    return 2 * per_angle * (2 / sc.base.omega_max + R / v_arc)


def test_path_times_equal_plan_path(planning):
    st, irm = planning.station, planning.irm
    tol = path_time_tolerance(st)
    assert tol < 1e-5  # still far below any real difference
    rng = np.random.default_rng(0)
    starts = [np.array(s.base_pose) for s in sample_scenes(st.scenario.sampler, 4, seed=1)]
    # Re-planning starts at valid cells next to the table (departure legs), and arbitrary ones.
    starts += list(irm.to_world(np.zeros(3))[rng.choice(len(irm), 4)])
    starts += [np.array([1.0, -0.4, 2.0]), np.array([0.0, 1.5, -0.3])]
    compared = 0
    for start in starts:
        est = np.array([*rng.uniform(-0.03, 0.03, 2), rng.uniform(-np.pi, np.pi)])
        goals = np.vstack(
            [
                irm.to_world(est)[rng.choice(len(irm), 60)],
                np.column_stack([rng.uniform(-2, 2, (20, 2)), rng.uniform(-np.pi, np.pi, 20)]),
            ]
        )
        expected = np.array([plan_path(st, start, g).time for g in goals])
        got = path_times(st, start, goals)
        np.testing.assert_array_equal(np.isfinite(got), np.isfinite(expected))
        fin = np.isfinite(expected)
        np.testing.assert_allclose(got[fin], expected[fin], rtol=0, atol=tol)
        compared += fin.sum()
    assert compared > 500  # most goals are reachable: the comparison is not vacuous


@pytest.fixture(scope="module")
def random_configs(planning):
    """Base poses around the table (N, 3) and arm configurations (N, 6)."""
    rng = np.random.default_rng(3)
    n = 400
    r, b = rng.uniform(0.7, 1.3, n), rng.uniform(-np.pi, np.pi, n)
    bases = np.column_stack([r * np.cos(b), r * np.sin(b), b + np.pi + rng.uniform(-1, 1, n)])
    return bases, rng.uniform(-np.pi, np.pi, (n, 6))


def test_table_clearance_kinematics_is_drakes(planning, random_configs):
    st = planning.station
    tc, checker = TableClearance(st), CollisionChecker(st)
    bases, q = random_configs
    X = tc.link_poses(bases[:20], q[:20])  # (20, 7, 4, 4)
    names = ARM_LINKS
    for n in range(20):
        checker.set_positions(st.full_q(bases[n], q[n]))
        for k, name in enumerate(names):
            body = st.plant.GetBodyByName(name)
            X_WL = st.plant.EvalBodyPoseInWorld(checker.plant_context, body).GetAsMatrix4()
            np.testing.assert_allclose(X[n, k], X_WL, atol=1e-12)


@pytest.mark.parametrize("margin", [0.0, 0.03])
def test_table_clearance_never_rejects_what_scenegraph_accepts(planning, random_configs, margin):
    st = planning.station
    tc, checker = TableClearance(st), CollisionChecker(st)
    bases, q = random_configs
    near = tc.too_close(bases, q, margin)
    assert 0.1 < near.mean() < 0.9  # it decides something either way
    for n in np.flatnonzero(near):
        checker.set_positions(st.full_q(bases[n], q[n]))
        assert checker.minimum_distance(max(margin, 1e-3)) < max(margin, 1e-9), n


def test_ik_nonempty_is_the_ik_set_test(planning):
    fast = MnmmPlanner(planning).fast_path
    assert fast is not None
    rng = np.random.default_rng(4)
    cells = planning.irm.to_world(np.zeros(3))
    positives = 0
    for i in rng.choice(len(cells), 40):
        base = cells[i] + rng.normal(0.0, [0.05, 0.05, 0.1])
        ests = np.column_stack([rng.normal(0.0, 0.03, (4, 2)), rng.uniform(-np.pi, np.pi, 4)])
        expected = [planning.solver.count(base, e) > 0 for e in ests]
        assert list(fast.ik_nonempty(base, ests)) == expected
        positives += sum(expected)
    assert 20 < positives < 150  # both answers occur


def test_table_test_changes_speed_not_plans(planning):
    """The table test only skips SceneGraph queries that would fail: without it (as for a
    table it cannot model) the plans are the same, given the same candidates (no limit on the
    SceneGraph checks, which the table test otherwise saves for candidates that may pass)."""
    with_test, without = MnmmPlanner(planning), MnmmPlanner(planning)
    assert with_test.fast_path is not None and without.fast_path is not None
    with_test.fast_path.checks = without.fast_path.checks = 10**6
    without.fast_path.table = None
    for scene in sample_scenes(planning.station.scenario.sampler, 3, seed=13):
        start, est = np.array(scene.base_pose), np.array(scene.object_pose)
        a, b = with_test.plan(start, est), without.plan(start, est)
        assert a is not None and b is not None
        np.testing.assert_array_equal(a.base_goal, b.base_goal)
        np.testing.assert_array_equal(a.q_pregrasp, b.q_pregrasp)


def test_fast_is_the_registered_mnmm(planning):
    planner = make_planner("mnmm", planning)
    assert isinstance(planner, MnmmPlanner) and planner.fast
    assert not MnmmPlanner(planning, fast=False).fast


def test_the_scenario_picks_the_solver_and_names_a_bad_one(planning):
    from drake_mm.config import ScenarioError, load_scenario
    from drake_mm.station import make_station
    from optimization.planners import PlanningContext

    sc = load_scenario(None, None, "planners: {mnmm_solver: snopt}")
    ctx = PlanningContext.create(make_station(sc), planning.irm)
    assert not make_planner("mnmm", ctx).fast
    assert make_planner("mnmm", planning).fast  # the default scenario: fast
    with pytest.raises(ScenarioError, match=r"planners\.mnmm_solver must be one of fast, snopt"):
        load_scenario(None, None, "planners: {mnmm_solver: ipopt}")


def test_fast_plan_is_consistent_and_deterministic(planning):
    st = planning.station
    w = st.scenario.planners.mnmm_manipulability_weight
    start, est = np.array([0.4, 2.7, -1.7]), np.array([0.01, -0.02, 0.6])
    a = MnmmPlanner(planning).plan(start, est)
    b = MnmmPlanner(planning).plan(start, est)
    assert a is not None and b is not None and a.q_pregrasp is not None
    np.testing.assert_array_equal(a.base_goal, b.base_goal)
    np.testing.assert_array_equal(a.q_pregrasp, b.q_pregrasp)
    assert a.objective == pytest.approx(a.path.time - w * ur_manipulability(a.q_pregrasp))
    assert a.path.time == pytest.approx(plan_path(st, start, a.base_goal).time)
    assert a.expected_ik == planning.solver.count(a.base_goal, est) > 0
    # Its IK set survives one sigma of the scenario's noise on the estimate.
    fast = MnmmPlanner(planning).fast_path
    assert fast is not None
    assert all(fast.ik_nonempty(a.base_goal, fast.estimate_shifts(start, est)))
    # Inside the trust region of a valid IRM cell.
    cells = planning.irm.to_world(est)
    d = np.abs(cells - a.base_goal)
    d[:, 2] = np.abs(np.mod(d[:, 2] + np.pi, 2 * np.pi) - np.pi)
    assert np.any(np.all(d <= [0.1 + 1e-9, 0.1 + 1e-9, 0.25 + 1e-9], axis=1))


# -- fast vs reference on the same scenes -------------------------------------------------------
def _run(planning, noise: PoseNoiseModel, replan: bool, n: int, seed: int):
    """Episodes of the fast and the reference solver on the same scenes: {name: [Episode]}."""
    st = planning.station
    ex = Executor(planning, SteppedScene(st, noise), replan=replan)
    scenes = sample_scenes(st.scenario.sampler, n, seed=seed)
    planners = {"fast": MnmmPlanner(planning), "reference": MnmmPlanner(planning, fast=False)}
    return {k: [ex.run(p, s) for s in scenes] for k, p in planners.items()}


@pytest.fixture(scope="module")
def ground_truth(planning):
    """Both solvers on 30 seeded scenes, object at its true pose, no re-planning: each
    episode executes exactly the one plan its solver returned."""
    return _run(planning, PoseNoiseModel(0.0, 0.0), replan=False, n=N_SCENES, seed=7)


def test_fast_succeeds_where_the_reference_does(ground_truth):
    fast, ref = ground_truth["fast"], ground_truth["reference"]
    assert [e.success for e in fast] == [e.success for e in ref]
    assert sum(e.success for e in ref) >= N_SCENES - 1


def test_fast_total_time_within_one_percent(planning, ground_truth):
    fast, ref = ground_truth["fast"], ground_truth["reference"]
    both = [i for i in range(N_SCENES) if fast[i].success and ref[i].success]
    t_fast = np.mean([fast[i].total_time for i in both])
    t_ref = np.mean([ref[i].total_time for i in both])
    assert t_fast <= 1.01 * t_ref, (t_fast, t_ref)
    # Scene by scene, navigation counts whole control steps of 1.5 s, which MNMM's continuous
    # objective does not see: a better objective can cost one step more on a scene (and save
    # one on another), never more than that.
    dt = planning.station.scenario.control.dt
    for i in both:
        assert fast[i].total_time <= 1.01 * ref[i].total_time + dt, i


def test_fast_objective_at_least_as_good(planning, ground_truth):
    """The MNMM program's own measure: the fast plan's objective (exact path time minus the
    weighted manipulability) is never worse than the reference's, up to the resolution of the
    polish grid (the reference's SNOPT optimum is continuous), unless the reference's plan
    loses its IK set when the estimate moves by one sigma of the noise model, which the fast
    path does not accept while it has a candidate that keeps it."""
    fast, ref = ground_truth["fast"], ground_truth["reference"]
    fast_path = MnmmPlanner(planning).fast_path
    assert fast_path is not None
    traded = 0
    for i in range(N_SCENES):
        a, b = fast[i].plans[0], ref[i].plans[0]
        if a.objective <= b.objective + 0.05:
            continue
        start = fast[i].path[0]
        shifted = fast_path.estimate_shifts(start, a.object_estimate)
        assert all(fast_path.ik_nonempty(a.base_goal, shifted)), i
        assert not all(fast_path.ik_nonempty(b.base_goal, shifted)), i
        traded += 1
    assert traded <= N_SCENES // 10


@pytest.mark.slow
def test_fast_with_paper_noise_and_replanning(planning):
    """The evaluation's setting on 100 scenes. Noise decides which scenes re-plan or fail (on a
    few scenes one solver's plan passes the arrival check and misses the true pose, the
    other's re-plans), so only totals are compared: successes within 2 of 100, mean total time
    within 1 %."""
    st = planning.station
    runs = _run(planning, PoseNoiseModel.from_config(st.scenario.noise), True, 100, seed=8)
    fast, ref = runs["fast"], runs["reference"]
    assert sum(e.success for e in fast) >= sum(e.success for e in ref) - 2
    both = [i for i in range(100) if fast[i].success and ref[i].success]
    t_fast = np.mean([fast[i].total_time for i in both])
    t_ref = np.mean([ref[i].total_time for i in both])
    assert t_fast <= 1.01 * t_ref, (t_fast, t_ref)

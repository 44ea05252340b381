"""The four planning baselines and the re-planning executor."""

import numpy as np
import pytest

from drake_mm.collision import CollisionChecker
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import sample_scenes
from drake_mm.stepped import SteppedScene
from optimization.executor import Executor
from optimization.planners import PLANNERS, make_planner
from optimization.planners.mnmm import MnmmPlanner


def test_unknown_planner_lists_the_known_ones(planning):
    with pytest.raises(KeyError, match="known: pbp, mdi, mni, mnmm"):
        make_planner("rrt", planning)


def test_pbp_ignores_the_object_pose(planning):
    pbp = make_planner("pbp", planning)
    start = np.array([2.7, 0.4, np.pi])
    a = pbp.plan(start, np.array([0.0, 0.0, 0.0]))
    b = pbp.plan(start, np.array([0.03, -0.02, 2.5]))
    np.testing.assert_array_equal(a.base_goal, b.base_goal)
    # ... and picks the ring pose with the fastest path (brute force over the ring).
    from optimization.navigation import plan_path

    times = [plan_path(planning.station, start, p).time for p in pbp.poses]
    assert a.path.time == pytest.approx(min(times))


def test_mdi_picks_the_closest_valid_cell(planning):
    mdi = make_planner("mdi", planning)
    start, est = np.array([0.3, -2.8, 1.4]), np.array([0.0, 0.0, 0.9])
    plan = mdi.plan(start, est)
    cells = planning.irm.to_world(est)
    d = np.hypot(cells[:, 0] - start[0], cells[:, 1] - start[1])
    assert np.hypot(*(plan.base_goal[:2] - start[:2])) == pytest.approx(d.min(), abs=1e-9)
    assert planning.solver.count(plan.base_goal, est) > 0


def test_mni_trades_time_against_ik_count(planning):
    mni = make_planner("mni", planning)
    start, est = np.array([-2.6, 0.5, -0.1]), np.array([0.0, 0.0, -2.0])
    plan = mni.plan(start, est)
    w = planning.station.scenario.planners.mni_ik_weight
    assert plan.objective == pytest.approx(plan.path.time - w * plan.expected_ik)
    assert plan.expected_ik == planning.solver.count(plan.base_goal, est)


def test_mnmm_solutions_satisfy_their_constraints(planning):
    mnmm = MnmmPlanner(planning)
    st = planning.station
    checker = CollisionChecker(st)
    d_min = st.scenario.planners.mnmm_min_distance
    for scene in sample_scenes(st.scenario.sampler, 6, seed=21):
        est = np.array(scene.object_pose) + np.array([0.01, -0.01, 0.02])
        plan = mnmm.plan(np.array(scene.base_pose), est)
        assert plan is not None and plan.q_pregrasp is not None
        # Re-checked with Drake FK and SceneGraph, independently of the solver.
        checker.set_positions(st.full_q(plan.base_goal, plan.q_pregrasp, est))
        X_WT = st.plant.CalcRelativeTransform(
            checker.plant_context, st.frames["world"], st.frames["tcp"]
        )
        residuals = []
        for g in range(len(st.X_OG)):
            X_pre = mnmm.pregrasp_pose(est, g)
            residuals.append(
                (
                    np.linalg.norm(X_WT.translation() - X_pre.translation()),
                    X_WT.rotation().inverse().multiply(X_pre.rotation()).ToAngleAxis().angle(),
                )
            )
        pos, ang = min(residuals)
        assert pos < 2e-5 and ang < 2e-4
        assert checker.minimum_distance(0.2) >= d_min - 1e-4
        assert planning.solver.count(plan.base_goal, est) > 0


def test_mnmm_program_is_inspectable(planning):
    mnmm = MnmmPlanner(planning)
    st = planning.station
    cell = int(np.argmax(planning.irm.best_manipulability))
    seed = mnmm._seed_of_cell(cell, planning.irm.poses[cell], np.zeros(3))
    assert seed is not None
    built = mnmm.build_program(
        np.array([2.8, 0, np.pi]), np.zeros(3), planning.irm.poses[cell], *seed
    )
    # Decision variables: all plant positions; costs: navigation (linear) + manipulability.
    assert built.prog.num_vars() == st.plant.num_positions()
    assert len(built.prog.linear_costs()) == 1 and len(built.prog.generic_costs()) == 1


@pytest.fixture(scope="module")
def paired_scenes(scenario):
    return sample_scenes(scenario.sampler, 12, seed=5)


@pytest.mark.parametrize("method", ["mdi", "mni", "mnmm"])
def test_ground_truth_without_replanning_always_succeeds(planning, paired_scenes, method):
    ex = Executor(planning, SteppedScene(planning.station, PoseNoiseModel(0, 0)), replan=False)
    planner = make_planner(method, planning)
    for scene in paired_scenes:
        ep = ex.run(planner, scene)
        assert ep.success, (scene.index, ep.failure)
        assert ep.replans == 0 and len(ep.plans) == 1


@pytest.mark.parametrize("method", list(PLANNERS))
def test_replanning_never_exceeds_three(planning, method):
    # Ten times the paper's noise forces re-plans.
    st = planning.station
    ex = Executor(planning, SteppedScene(st, PoseNoiseModel(0.1, 0.1)), replan=True)
    planner = make_planner(method, planning)
    eps = [ex.run(planner, s) for s in sample_scenes(st.scenario.sampler, 8, seed=9)]
    assert max(e.replans for e in eps) <= 3
    assert all(len(e.plans) == e.replans + 1 or e.failure for e in eps)
    if method != "pbp":
        assert sum(e.replans for e in eps) > 0


def test_smallest_is_the_head_of_a_stable_argsort():
    from optimization.planners.base import smallest

    rng = np.random.default_rng(0)
    for n, k in [(1000, 48), (50, 48), (48, 48), (10, 64), (5000, 1)]:
        x = rng.integers(0, 20, n).astype(float)  # many ties, also at the k-th value
        np.testing.assert_array_equal(smallest(x, k), np.argsort(x, kind="stable")[:k])
        y = rng.normal(size=n)
        np.testing.assert_array_equal(smallest(y, k), np.argsort(y, kind="stable")[:k])


def test_scalar_wrap_angle_equals_the_array_path():
    from drake_mm.se2 import wrap_angle

    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(-60, 60, 20000), np.arange(-20, 21) * np.pi, [0.0, -0.0]])
    scalar = np.array([wrap_angle(float(v)) for v in x])
    np.testing.assert_array_equal(scalar, wrap_angle(x))
    assert np.all((scalar >= -np.pi) & (scalar < np.pi))

"""Navigation: the closed-form path is collision-free and exact, never faster than the casadi
NLP optimum, and the osqp safety filter keeps the footprint off the table."""

import numpy as np
import pytest

from drake_mm.collision import CollisionChecker
from drake_mm.noise import PoseNoiseModel
from drake_mm.stepped import SteppedScene, integrate_unicycle
from optimization.navigation import (
    Footprint,
    SafetyFilter,
    execute_path,
    plan_path,
    solve_min_time_nlp,
)


def _pairs(irm, n, seed, station=None):
    """Start poses like the scene sampler's, goals from the IRM (near the table) that keep the
    navigation margin from the table (the planners skip the others)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        d, b = rng.uniform(2.5, 3.0), rng.uniform(-np.pi, np.pi)
        start = np.array([d * np.cos(b), d * np.sin(b), b + np.pi + rng.uniform(-0.35, 0.35)])
        goal = irm.to_world((0.0, 0.0, rng.uniform(-np.pi, np.pi)))[rng.integers(len(irm))]
        if station is None or Footprint.of(station).clearance(goal) >= 0:
            out.append((start, goal))
    return out


def test_executed_path_reaches_the_goal_without_collision(station, irm):
    scene = SteppedScene(station, PoseNoiseModel(0, 0))
    sc = station.scenario
    blocked = 0
    for start, goal in _pairs(irm, 25, seed=0, station=station):
        path = plan_path(station, start, goal)
        if not np.isfinite(path.time):
            # Only goals whose straight final approach would sweep into the table; rare.
            blocked += 1
            continue
        cmds = path.commands(sc.base.v_max, sc.base.omega_max, sc.control.dt)
        scene.reset(base_pose=start)
        for c in cmds:
            assert abs(c[0]) <= sc.base.v_max + 1e-12 and abs(c[1]) <= sc.base.omega_max + 1e-12
            r = scene.step(c[0], c[1])
            assert not r.collided, r.contacts
        np.testing.assert_allclose(scene.base_pose[:2], goal[:2], atol=1e-9)
        assert abs(np.angle(np.exp(1j * (scene.base_pose[2] - goal[2])))) < 1e-9
        # The stepped time is the path time rounded up per segment.
        assert len(cmds) * sc.control.dt >= path.time - 1e-9
    assert blocked <= 5


def test_path_time_is_the_sum_of_its_segments_at_the_limits(station):
    # Straight drive of 1 m toward a goal outside the safety circle, no turns: 10 s.
    path = plan_path(station, np.array([3.0, 0.0, np.pi]), np.array([2.0, 0.0, np.pi]))
    assert path.time == pytest.approx(10.0)
    # Goal inside: a base facing the table at 0.9 m from a start straight behind it.
    path = plan_path(station, np.array([3.0, 0.0, np.pi]), np.array([0.9, 0.0, np.pi]))
    assert path.time == pytest.approx(21.0)


def test_blocked_goal_is_infinite(station):
    assert plan_path(station, np.array([3.0, 0, 0]), np.array([0.5, 0, 0])).time == np.inf


@pytest.mark.parametrize("k", range(6))
def test_closed_form_is_never_below_the_nlp_optimum(station, irm, k):
    start, goal = _pairs(irm, 6, seed=11, station=station)[k]
    path = plan_path(station, start, goal)
    res = solve_min_time_nlp(station, start, goal, path)
    assert res.success, res.status
    assert path.time >= res.time - 1e-6
    # The NLP's own solution respects the limits and keeps the footprint off the table.
    sc = station.scenario
    assert np.abs(res.controls[:, 0]).max() <= sc.base.v_max + 1e-6
    assert np.abs(res.controls[:, 1]).max() <= sc.base.omega_max + 1e-6
    checker = CollisionChecker(station)
    for x in res.states:
        checker.set_positions(station.full_q(x, sc.arm.tucked))
        assert not any(c.category == "base-table" for c in checker.contacts())
    np.testing.assert_allclose(res.states[-1][:2], goal[:2], atol=1e-5)


def test_safety_filter_never_lets_the_footprint_in(station):
    filt = SafetyFilter(station)
    fp = Footprint.of(station)
    checker = CollisionChecker(station)
    tucked = station.scenario.arm.tucked
    rng = np.random.default_rng(7)
    dt = station.scenario.control.dt
    for _ in range(40):
        b = rng.uniform(-np.pi, np.pi)
        pose = np.array([1.2 * np.cos(b), 1.2 * np.sin(b), rng.uniform(-np.pi, np.pi)])
        for _ in range(25):
            # Adversarial: full speed toward the table centre, forward or backward, turning.
            toward = np.arctan2(-pose[1], -pose[0])
            forward = np.cos(toward - pose[2]) > 0
            u_nom = np.array([0.1 if forward else -0.1, rng.choice([-0.25, 0.0, 0.25])])
            u, _ = filt.filter(pose, u_nom)
            for s in np.linspace(0, dt, 7)[1:]:
                p = integrate_unicycle(pose, u[0], u[1], s)
                assert fp.clearance(p) >= -1e-9
            pose = integrate_unicycle(pose, u[0], u[1], dt)
            checker.set_positions(station.full_q(pose, tucked))
            assert not any(c.category == "base-table" for c in checker.contacts())


def test_safety_filter_leaves_safe_commands_alone(station):
    filt = SafetyFilter(station)
    u, changed = filt.filter(np.array([2.5, 0.0, np.pi]), np.array([0.1, 0.2]))
    assert not changed
    np.testing.assert_array_equal(u, [0.1, 0.2])


def test_execute_path_matches_the_stepped_scene(station):
    path = plan_path(station, np.array([0.0, 2.8, -1.0]), np.array([0.0, -1.0, np.pi / 2]))
    sc = station.scenario
    cmds = path.commands(sc.base.v_max, sc.base.omega_max, sc.control.dt)
    np.testing.assert_allclose(
        execute_path(np.array([0.0, 2.8, -1.0]), cmds, sc.control.dt)[:2], [0.0, -1.0], atol=1e-9
    )


@pytest.mark.parametrize("inside", [0.0, 1e-15, -1e-15])
def test_paths_between_points_on_the_safety_circle_leave_along_its_tangent(inside):
    """Departure and approach points from inside the safety circle lie on it, up to rounding
    (either side). The path between two such points is the arc alone, entered and left along
    the tangent (hand geometry): heading = angle of the point + pi/2 counter-clockwise,
    - pi/2 clockwise; the zero-length tangent lines carry that heading too."""
    from optimization.navigation import circle_path_options

    R = 1.2
    a, b = 0.3, 1.9  # angles of D and P on the circle
    D = R * (1 - inside) * np.array([np.cos(a), np.sin(a)])
    P = R * (1 + inside) * np.array([[np.cos(b), np.sin(b)]])
    options = [pieces for pieces, valid in circle_path_options(D, P, R) if valid[0]]
    assert len(options) == 2  # around either way; the chord crosses the circle
    for pieces, sense in zip(options, (1.0, -1.0)):
        (k1, h1, l1, _), (k2, h2, l2, c2), (k3, h3, l3, _) = pieces
        assert (k1, k2, k3) == ("line", "arc", "line")
        assert abs(l1) < 1e-6 and np.all(np.abs(l3) < 1e-6)
        sweep = (b - a) if sense > 0 else 2 * np.pi - (b - a)
        assert float(np.squeeze(l2)) == pytest.approx(R * sweep, abs=1e-6)
        assert c2 == pytest.approx(sense / R)
        for h, angle in ((h1, a), (h2, a), (h3, b)):
            err = np.angle(np.exp(1j * (np.squeeze(h) - (angle + sense * np.pi / 2))))
            assert abs(err) < 1e-6

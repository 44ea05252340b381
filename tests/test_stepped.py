"""The stepped scene: exact unicycle integration, clamping, collisions, noisy observations."""

import numpy as np
import pytest

from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import sample_scenes
from drake_mm.se2 import wrap_angle
from drake_mm.stepped import SteppedScene, integrate_unicycle

#: Hand computations of the acceleration-limited arm: a few IEEE +, *, / (no transcendental
#: functions, which differ across CPUs) on angles below 2 pi, so rounding stays below ~1e-14
#: rad; 1e-12 leaves a 100x margin and is still 1e9 x smaller than any modelling error.
HAND_TOL = 1e-12


def _euler(pose, v, w, t, n=200_000):
    """Midpoint-rule quadrature of the unicycle ODE (independent of the closed form)."""
    x, y, th = pose
    h = t / n
    ths = th + w * h * (np.arange(n) + 0.5)
    return np.array([x + v * h * np.cos(ths).sum(), y + v * h * np.sin(ths).sum(), th + w * t])


def test_integrate_unicycle_matches_fine_quadrature():
    for v, w in [(0.1, 0.25), (0.07, -0.2), (-0.1, 0.1), (0.1, 0.0)]:
        exact = integrate_unicycle(np.array([0.3, -0.2, 1.0]), v, w, 1.5)
        ref = _euler((0.3, -0.2, 1.0), v, w, 1.5)
        np.testing.assert_allclose(exact[:2], ref[:2], atol=1e-9)
        assert wrap_angle(exact[2] - ref[2]) == pytest.approx(0.0, abs=1e-12)


def test_known_command_sequence_reaches_the_exact_pose(station):
    scene = SteppedScene(station, PoseNoiseModel(0, 0))
    scene.reset(base_pose=(3.0, 0.0, np.pi))
    # Hand computation: 4 steps straight (0.1 m/s * 1.5 s each = 0.6 m) -> x = 2.4;
    # then turn in place at 0.25 rad/s for 2 steps -> theta = pi + 0.75;
    # then 2 steps of a circular arc with radius r = v / w = 0.4 m turning another 0.75 rad.
    for _ in range(4):
        scene.step(0.1, 0.0)
    np.testing.assert_allclose(scene.base_pose, [2.4, 0.0, -np.pi], atol=1e-12)
    for _ in range(2):
        scene.step(0.0, 0.25)
    th0 = np.pi + 0.75
    assert wrap_angle(scene.base_pose[2] - th0) == pytest.approx(0, abs=1e-12)
    for _ in range(2):
        r = scene.step(0.1, 0.25)
    th1 = th0 + 0.75
    expected = [2.4 + 0.4 * (np.sin(th1) - np.sin(th0)), -0.4 * (np.cos(th1) - np.cos(th0))]
    np.testing.assert_allclose(r.base_pose[:2], expected, atol=1e-12)
    assert r.time == pytest.approx(8 * 1.5)
    assert not r.collided


def test_commands_are_clamped_and_arm_integrates(station):
    scene = SteppedScene(station)
    q0 = np.array(station.scenario.arm.tucked)
    scene.reset(base_pose=(3.0, 0.0, 0.0), rng=np.random.default_rng(0))
    r = scene.step(5.0, -3.0, [1.0, 0, 0, 0, 0, -0.2])
    assert r.clamped
    np.testing.assert_allclose(r.command, [0.1, -0.25, 0.5, 0, 0, 0, 0, -0.2])
    np.testing.assert_allclose(r.q_arm, q0 + 1.5 * np.array([0.5, 0, 0, 0, 0, -0.2]))


def test_bad_commands_and_initial_conditions_raise(station):
    scene = SteppedScene(station)
    scene.reset(base_pose=(3.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="NaN"):
        scene.step(np.nan, 0.0)
    with pytest.raises(ValueError, match="6 entries"):
        scene.step(0.1, 0.0, [0.0, 0.0])
    with pytest.raises(ValueError, match="off the table"):
        scene.reset(base_pose=(3.0, 0.0, 0.0), object_pose=(0.5, 0.0, 0.0))
    with pytest.raises(ValueError, match="base-table"):
        scene.reset(base_pose=(0.6, 0.0, 0.0))


def test_driving_into_the_table_reports_base_table_and_stops(station):
    scene = SteppedScene(station, PoseNoiseModel(0, 0))
    scene.reset(base_pose=(1.2, 0.0, np.pi))
    # The front edge is at x = 1.2 - 0.45 = 0.75; the table edge at 0.425. 0.325 m is hit in
    # the 3rd step (after 0.3 m two steps are clear).
    results = [scene.step(0.1, 0.0) for _ in range(3)]
    assert not results[0].collided and not results[1].collided
    assert "base-table" in results[2].categories()
    # The robot stopped at the first colliding sub-instant, inside step 3.
    assert 0.9 - 0.15 <= scene.base_pose[0] <= 0.9


def test_folding_the_elbow_ends_in_a_self_collision(station):
    scene = SteppedScene(station, PoseNoiseModel(0, 0))
    q = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])  # arm straight up
    scene.reset(base_pose=(3.0, 0.0, 0.0), q_arm=q)
    # Folding the elbow at 0.5 rad/s brings the wrist back onto the upper arm / shoulder
    # before the elbow reaches pi (the 0.39 m forearm would lie on the 0.425 m upper arm), or
    # onto the base top when the fold points down: either way a collision within 8 steps
    # (8 * 0.75 rad = 6 rad of travel, clamped at the 2 pi limit).
    r = None
    for _ in range(8):
        r = scene.step(0.0, 0.0, [0, 0, 0.5, 0, 0, 0])
        if r.collided:
            break
    assert r is not None and r.collided
    assert r.categories() & {"arm-self", "arm-base"}
    assert r.collision_time is not None and 0 < r.collision_time <= scene.dt


def test_observation_noise_is_seeded(station):
    scenes = sample_scenes(station.scenario.sampler, 3, seed=4)
    a, b = SteppedScene(station), SteppedScene(station)
    obs_a = [a.reset(scenes[1])] + [a.step(0.1, 0.1).observation for _ in range(3)]
    obs_b = [b.reset(scenes[1])] + [b.step(0.1, 0.1).observation for _ in range(3)]
    np.testing.assert_array_equal(np.array(obs_a), np.array(obs_b))
    truth = a.true_object_in_base()
    assert np.hypot(*(obs_a[-1][:2] - truth[:2])) < 0.2  # ~1 % of ~2.5 m, far below 20 cm


def _accel_limited():
    from drake_mm.config import load_scenario
    from drake_mm.station import make_station

    sc = load_scenario(scenario_text="{control: {arm_dynamics: accel_limited}}")
    return SteppedScene(make_station(sc), PoseNoiseModel(0, 0))


def test_an_accel_limited_arm_ramps_carries_its_velocity_over_and_brakes_by_hand():
    scene = _accel_limited()
    scene.reset(base_pose=(3.0, 0.0, 0.0))
    q0 = scene.q_arm.copy()
    cmd = [0.5, 0, 0, 0, 0, -0.2]  # at 0.25 rad/s^2: 2 s and 0.8 s to reach
    r = scene.step(0.0, 0.0, cmd)
    # Hand computation, joint 1: still ramping after 1.5 s: 0.25 * 1.5^2 / 2 = 0.28125 rad,
    # at 0.375 rad/s; joint 6: 0.8 s of ramp (0.08 rad) then 0.7 s at 0.2 rad/s (0.14 rad).
    np.testing.assert_allclose(r.q_arm - q0, [0.28125, 0, 0, 0, 0, -0.22], atol=HAND_TOL)
    np.testing.assert_allclose(scene.arm_velocity, [0.375, 0, 0, 0, 0, -0.2], atol=HAND_TOL)
    # The next step starts at that velocity: 0.5 s more ramp, then 1 s at full speed.
    r = scene.step(0.0, 0.0, cmd)
    np.testing.assert_allclose(r.q_arm - q0, [1.0, 0, 0, 0, 0, -0.52], atol=HAND_TOL)
    # Braking: v / a s, v^2 / (2 a) rad further (2 s and 0.5 rad for joint 1).
    q1 = scene.q_arm.copy()
    duration, contacts = scene.brake()
    assert duration == pytest.approx(2.0, abs=HAND_TOL) and contacts == []
    np.testing.assert_allclose(scene.q_arm - q1, [0.5, 0, 0, 0, 0, -0.08], atol=HAND_TOL)
    assert not np.any(scene.arm_velocity)
    assert scene.brake() == (0.0, [])  # at rest


def test_the_default_arm_stops_at_once(station):
    scene = SteppedScene(station, PoseNoiseModel(0, 0))
    scene.reset(base_pose=(3.0, 0.0, 0.0))
    q0 = scene.q_arm.copy()
    r = scene.step(0.0, 0.0, [0.5, 0, 0, 0, 0, 0])
    assert r.q_arm[0] - q0[0] == pytest.approx(0.75, abs=HAND_TOL)
    assert scene.brake() == (0.0, []) and np.array_equal(scene.q_arm, r.q_arm)


def test_an_accel_limited_base_ramps_and_stops_for_the_grasp_by_hand(station):
    """``control.base_dynamics: accel_limited`` (the simulator's plant-step reference, h =
    0.01 s): from rest at 0.1 m/s and 0.5 m/s^2, v reaches k a h after plant step k, so one
    1.5 s step covers sum_{k<=20} k a h^2 + 1.3 s * v = 0.0105 + 0.13 m; stopping from v holds
    one plant step (v h = 0.001 m), then sum_{k<20} (v - k a h) h = 0.0095 m, 21 plant steps.
    A few IEEE +, *, / on numbers below 4 at heading 0 (cos 0 = 1, sin 0 = 0 exactly): within
    HAND_TOL."""
    from drake_mm.config import load_scenario
    from drake_mm.station import make_station

    sc = load_scenario(scenario_text="{control: {base_dynamics: accel_limited}}")
    scene = SteppedScene(make_station(sc), PoseNoiseModel(0, 0))
    scene.reset(base_pose=(-3.0, 0.0, 0.0))
    r = scene.step(0.1, 0.0)
    assert r.base_pose[0] + 3.0 == pytest.approx(0.0105 + 0.13, abs=HAND_TOL)
    np.testing.assert_array_equal(scene.base_twist, [0.1, 0.0])
    assert scene.rest_pose()[0] - r.base_pose[0] == pytest.approx(0.001 + 0.0095, abs=HAND_TOL)
    duration, contacts = scene.brake()
    assert duration == pytest.approx(21 * 0.01, abs=HAND_TOL) and contacts == []
    assert scene.base_pose[0] - r.base_pose[0] == pytest.approx(0.0105, abs=HAND_TOL)
    assert not np.any(scene.base_twist) and scene.brake() == (0.0, [])
    # The default base stops at once.
    instant = SteppedScene(station, PoseNoiseModel(0, 0))
    instant.reset(base_pose=(-3.0, 0.0, 0.0))
    assert instant.step(0.1, 0.0).base_pose[0] + 3.0 == pytest.approx(0.15, abs=HAND_TOL)
    assert instant.brake() == (0.0, []) and instant.rest_pose()[0] == instant.base_pose[0]


def test_braking_into_the_arm_itself_is_reported_where_it_happens():
    scene = _accel_limited()
    scene.reset(base_pose=(3.0, 0.0, 0.0))
    r = scene.step(0.0, 0.0, [0, 0, 0, 0, -0.5, 0])  # a free step toward the upper arm...
    assert not r.collided
    q1, v1 = scene.q_arm.copy(), scene.arm_velocity.copy()
    duration, contacts = scene.brake()  # ... whose 0.28 rad overshoot is not
    assert contacts and {c.category for c in contacts} == {"arm-self"}
    assert 0.0 < duration < abs(v1[4]) / 0.25
    # Where it stopped: the braking formula at that instant, and that configuration collides.
    expected = q1 + v1 * duration - 0.5 * np.sign(v1) * 0.25 * duration**2
    np.testing.assert_allclose(scene.q_arm, expected, atol=HAND_TOL)
    assert scene.checker.in_collision()

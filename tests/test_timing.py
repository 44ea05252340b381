"""Closed-form time models against Drake's Toppra and hand computations."""

import itertools

import numpy as np
import pytest

from drake_mm.timing import (
    gap_to_solutions,
    grasp_time,
    joint_motion_time,
    nearest_equivalent,
    rotate_translate_rotate_time,
    single_joint_time,
    toppra_joint_motion_time,
)

LIM = 2 * np.pi


def test_single_joint_profiles_by_hand():
    # v = 0.5, a = 0.25: the trapezoid needs D >= v^2/a = 1 rad.
    # D = 2 rad: accelerate 2 s (0.5 rad), cruise 2 s (1 rad), decelerate 2 s (0.5 rad) -> 6 s.
    assert single_joint_time(2.0, 0.5, 0.25) == pytest.approx(6.0)
    # D = 0.25 rad (triangle): 2 * sqrt(D / a) = 2 s, peak speed a * 1 s = 0.25 < 0.5.
    assert single_joint_time(0.25, 0.5, 0.25) == pytest.approx(2.0)
    # Continuity at the switch D = 1: both formulas give 4 s.
    assert single_joint_time(1.0, 0.5, 0.25) == pytest.approx(4.0)
    assert single_joint_time(0.0, 0.5, 0.25) == 0.0


def test_synchronised_time_is_that_of_the_largest_travel():
    q0 = np.zeros(6)
    q1 = np.array([0.1, -2.0, 0.3, 0.0, 1.0, -0.5])
    assert joint_motion_time(q0, q1) == pytest.approx(6.0)
    batch = np.stack([q1, q1 / 8])
    np.testing.assert_allclose(joint_motion_time(q0, batch), [6.0, 2.0])


@pytest.mark.parametrize("seed", range(6))
def test_closed_form_within_one_percent_of_toppra(seed):
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-np.pi, np.pi, 6)
    # Mix long (trapezoidal) and short (triangular) motions.
    scale = 1.0 if seed % 2 == 0 else 0.08
    q1 = q0 + scale * rng.uniform(-np.pi, np.pi, 6)
    closed = float(joint_motion_time(q0, q1, 0.5, 0.25))
    toppra = toppra_joint_motion_time(q0, q1, 0.5, 0.25)
    assert closed == pytest.approx(toppra, rel=0.01)


def test_grasp_time_picks_the_fastest_solution():
    q = np.zeros(6)
    sols = np.array([[2.0, 0, 0, 0, 0, 0], [0.0, 0, 0, 0.25, 0, 0], [0, 1.0, 0, 0, 0, 0]])
    g = grasp_time(q, sols)
    assert g.index == 1 and g.time == pytest.approx(2.0)
    np.testing.assert_array_equal(g.target, sols[1])
    with pytest.raises(ValueError, match="at least one"):
        grasp_time(q, np.zeros((0, 6)))


def test_equivalent_target_by_hand():
    # From 3.0 rad, the wrapped solution -3.0 is 6.0 rad away; its equivalent -3.0 + 2 pi
    # (3.283, inside +-2 pi) only 0.283 rad.
    q = np.array([3.0, 0, 0, 0, 0, 0])
    sol = np.array([[-3.0, 0, 0, 0, 0, 0]])
    g = grasp_time(q, sol)
    assert g.target[0] == pytest.approx(-3.0 + 2 * np.pi)
    assert g.time == pytest.approx(2 * np.sqrt((2 * np.pi - 6.0) / 0.25))
    # From -6 the solution 1.0 is reached nearest at 1 - 2 pi = -5.28 (inside +-2 pi).
    assert nearest_equivalent(np.full(6, -6.0), np.ones(6))[0] == pytest.approx(1 - 2 * np.pi)
    # With limits of +-pi no equivalent exists.
    assert nearest_equivalent(np.full(6, 3.0), np.full(6, -3.0), -np.pi, np.pi)[0] == -3.0


def _brute_force_grasp_time(q, sols, v, a):
    """Every combination of 2 pi-shifts of every joint within +-2 pi (3^6 per solution)."""
    best = np.inf
    for s in sols:
        options = [
            [s[j] + 2 * np.pi * k for k in (-1, 0, 1) if abs(s[j] + 2 * np.pi * k) <= LIM]
            for j in range(6)
        ]
        for combo in itertools.product(*options):
            best = min(best, float(joint_motion_time(q, np.array(combo), v, a)))
    return best


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("limits", ["uniform", "authors", "mixed"])
def test_equivalent_grasp_time_matches_brute_force(seed, limits):
    rng = np.random.default_rng(seed)
    v, a = {
        "uniform": (0.5, 0.25),
        "authors": ([0.5] * 3 + [1.0] * 3, [0.25] * 3 + [0.5] * 3),
        "mixed": (rng.uniform(0.3, 1.2, 6), rng.uniform(0.1, 0.8, 6)),
    }[limits]
    q = rng.uniform(-LIM, LIM, 6)
    sols = rng.uniform(-np.pi, np.pi, (4, 6))  # wrapped, as IK sets report them
    g = grasp_time(q, sols, v, a)
    assert g.time == pytest.approx(_brute_force_grasp_time(q, sols, v, a), rel=1e-12)
    assert np.all(np.abs(g.target) <= LIM + 1e-12)
    np.testing.assert_allclose(
        np.mod(g.target - sols[g.index], 2 * np.pi) % (2 * np.pi), 0, atol=1e-9
    )


@pytest.mark.parametrize("seed", range(3))
def test_equivalent_grasp_time_agrees_with_toppra_on_the_chosen_target(seed):
    rng = np.random.default_rng(10 + seed)
    q = rng.uniform(-LIM, LIM, 6)
    sols = rng.uniform(-np.pi, np.pi, (3, 6))
    for v, a in ((0.5, 0.25), ([0.5] * 3 + [1.0] * 3, [0.25] * 3 + [0.5] * 3)):
        g = grasp_time(q, sols, v, a)
        assert g.time == pytest.approx(toppra_joint_motion_time(q, g.target, v, a), rel=0.01)


@pytest.mark.parametrize("seed", range(4))
def test_per_joint_limits_within_one_percent_of_toppra(seed):
    rng = np.random.default_rng(20 + seed)
    v, a = rng.uniform(0.3, 1.2, 6), rng.uniform(0.1, 0.8, 6)
    q0 = rng.uniform(-np.pi, np.pi, 6)
    q1 = q0 + (1.0 if seed % 2 == 0 else 0.08) * rng.uniform(-np.pi, np.pi, 6)
    closed = float(joint_motion_time(q0, q1, v, a))
    assert closed == pytest.approx(toppra_joint_motion_time(q0, q1, v, a), rel=0.01)


def test_per_joint_limits_by_hand():
    # A 2 rad wrist move at 1 rad/s, 0.5 rad/s^2: trapezoid 2/1 + 1/0.5 = 4 s (6 s at the
    # shoulder limits); a 0.5 rad shoulder move alongside (triangle, 2 sqrt(0.5/0.25) = 2.83 s)
    # does not bound it.
    v, a = [0.5] * 3 + [1.0] * 3, [0.25] * 3 + [0.5] * 3
    q1 = np.array([0.5, 0, 0, 2.0, 0, 0])
    assert joint_motion_time(np.zeros(6), q1, v, a) == pytest.approx(4.0)
    assert joint_motion_time(np.zeros(6), q1) == pytest.approx(6.0)
    with pytest.raises(ValueError, match="v_max"):
        joint_motion_time(np.zeros(6), q1, [1.0, 2.0], 0.25)
    with pytest.raises(ValueError, match="a_max"):
        joint_motion_time(np.zeros(6), q1, 0.5, -1.0)


def test_gap_uses_equivalents_and_the_given_joints():
    q = np.array([3.0, 0.0, 0.0, 3.0, 0.0, 0.0])
    sols = np.array([[-3.0, 0.1, 0.0, -3.0, 0.0, 0.0]])
    assert gap_to_solutions(q, sols, (0, 1)) == pytest.approx(2 * np.pi - 6.0)
    # The elbow is measured to the wrapped value: it cannot pass +-pi.
    q_elbow = np.array([0.0, 0.0, 2.5, 0.0, 0.0, 0.0])
    sol = np.array([[0.0, 0.0, -3.0, 0.0, 0.0, 0.0]])  # 3.28 would be 0.78 rad away, across pi
    assert gap_to_solutions(q_elbow, sol, (2,)) == pytest.approx(5.5)
    assert gap_to_solutions(q_elbow, sol, (2,), wrapped_only=()) == pytest.approx(2 * np.pi - 5.5)
    assert gap_to_solutions(q, sols, range(6)) == pytest.approx(2 * np.pi - 6.0)
    assert gap_to_solutions(q, np.zeros((0, 6)), range(6)) == np.inf


def test_rotate_translate_rotate_by_hand():
    # Facing the goal 1 m ahead, arriving with the same heading: 1 m / 0.1 m/s = 10 s.
    assert rotate_translate_rotate_time([0, 0, 0], [1, 0, 0]) == pytest.approx(10.0)
    # Goal 1 m to the left, final heading +pi/2: turn pi/2 (2 pi s), drive 10 s, no final turn.
    assert rotate_translate_rotate_time([0, 0, 0], [0, 1, np.pi / 2]) == pytest.approx(
        10.0 + (np.pi / 2) / 0.25
    )
    # Goal behind, same heading: drive backwards, no turns.
    assert rotate_translate_rotate_time([0, 0, 0], [-1, 0, 0]) == pytest.approx(10.0)
    # Turn in place by pi.
    assert rotate_translate_rotate_time([0, 0, 0], [0, 0, np.pi]) == pytest.approx(np.pi / 0.25)

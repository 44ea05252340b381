"""Closed-form time models against Drake's Toppra and hand computations."""

import numpy as np
import pytest

from drake_mm.timing import (
    grasp_time,
    joint_motion_time,
    rotate_translate_rotate_time,
    single_joint_time,
    toppra_joint_motion_time,
)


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
    t, k = grasp_time(q, sols)
    assert k == 1 and t == pytest.approx(2.0)
    with pytest.raises(ValueError, match="at least one"):
        grasp_time(q, np.zeros((0, 6)))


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

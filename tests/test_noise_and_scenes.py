"""Pose-noise statistics and seeded scene sampling."""

import numpy as np
import pytest

from drake_mm.config import SamplerConfig
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import sample_scenes
from drake_mm.se2 import wrap_angle


def test_noise_standard_deviation_grows_with_distance():
    model = PoseNoiseModel(0.01, 0.01)
    rng = np.random.default_rng(0)
    for d in (0.5, 2.0, 3.0):
        pose = np.array([d, 0.0, 0.3])
        obs = np.array([model.observe(pose, rng) for _ in range(20000)])
        err = obs - pose
        err[:, 2] = wrap_angle(err[:, 2])
        # Sample std of 20k draws is within ~1.5 % of sigma (3 standard errors).
        np.testing.assert_allclose(err.std(axis=0), [0.01 * d, 0.01 * d, 0.01 * d], rtol=0.03)
        np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=0.03 * 0.01 * d)


def test_zero_noise_is_ground_truth_and_draws_are_fresh():
    rng = np.random.default_rng(0)
    pose = np.array([1.0, -2.0, 0.5])
    np.testing.assert_array_equal(PoseNoiseModel(0, 0).observe(pose, rng), pose)
    model = PoseNoiseModel()
    a, b = model.observe(pose, rng), model.observe(pose, rng)
    assert not np.array_equal(a, b)
    with pytest.raises(ValueError, match="finite"):
        model.observe(np.array([np.nan, 0, 0]), rng)


def test_shifts_are_k_sigma_along_each_axis_of_the_base_frame():
    # 0.6 m, 0.8 m away: d = 1 m, so sigma_xy = 0.02 m and sigma_yaw = 0.03 rad; 2 sigma each.
    shifts = PoseNoiseModel(0.02, 0.03).shifts(np.array([0.6, 0.8, 1.0]), 2.0)
    expected = [(0, 0, 0), (-0.04, 0, 0), (0.04, 0, 0), (0, -0.04, 0), (0, 0.04, 0)]
    expected += [(0, 0, -0.06), (0, 0, 0.06)]
    # Each offset is 2 * factor * hypot(0.6, 0.8): hypot is within ~1 ulp of 1 on any libm and
    # the two products add ~2 ulp, so the error is below 1e-16 * 0.06 * 4 ≈ 3e-17; 1e-12 leaves
    # room for a libm that is several ulp off and still fails on any wrong axis or sign.
    np.testing.assert_allclose(shifts, expected, rtol=0, atol=1e-12)
    # No noise on an axis, or no margin: that axis (every axis) is left out.
    assert len(PoseNoiseModel(0.02, 0.0).shifts(np.array([1.0, 0, 0]), 2.0)) == 5
    assert len(PoseNoiseModel(0.02, 0.03).shifts(np.array([1.0, 0, 0]), 0.0)) == 1
    assert len(PoseNoiseModel(0.0, 0.0).shifts(np.array([1.0, 0, 0]), 2.0)) == 1


def test_same_seed_same_scenes_and_prefix_stable():
    cfg = SamplerConfig()
    a, b = sample_scenes(cfg, 50, seed=7), sample_scenes(cfg, 50, seed=7)
    assert a == b
    assert sample_scenes(cfg, 10, seed=7) == a[:10]
    assert sample_scenes(cfg, 10, seed=8) != a[:10]
    # The per-scene noise generators repeat as well.
    assert a[3].rng().standard_normal() == b[3].rng().standard_normal()


def test_scene_distribution_matches_config():
    cfg = SamplerConfig()
    scenes = sample_scenes(cfg, 2000, seed=1)
    P = np.array([s.base_pose for s in scenes])
    dist = np.hypot(P[:, 0], P[:, 1])
    assert dist.min() >= 2.5 and dist.max() <= 3.0
    # Heading toward the object within +-20 degrees.
    to_object = np.arctan2(-P[:, 1], -P[:, 0])
    err = np.abs(wrap_angle(P[:, 2] - to_object))
    assert err.max() <= np.deg2rad(20) + 1e-12 and err.max() > np.deg2rad(19)
    yaw = np.array([s.object_pose[2] for s in scenes])
    assert yaw.min() >= -np.pi and yaw.max() < np.pi
    # Bearings cover the circle.
    assert np.histogram(np.arctan2(P[:, 1], P[:, 0]), bins=8)[0].min() > 150


def test_random_heading_option():
    cfg = SamplerConfig(random_heading=True)
    P = np.array([s.base_pose for s in sample_scenes(cfg, 500, seed=2)])
    to_object = np.arctan2(-P[:, 1], -P[:, 0])
    assert np.abs(wrap_angle(P[:, 2] - to_object)).max() > np.deg2rad(150)

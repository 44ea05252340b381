"""Layer 1's shaped reward toward the nearest robust base pose (rl/reach.py)."""

import math

import numpy as np
import pytest

from drake_mm.config import IrmConfig, load_scenario
from drake_mm.irm import Irm, grid_poses
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import Scene
from drake_mm.se2 import compose, relative
from rl.reach import ReachShaping, RobustTimeToGo, robust_cells


def _map(poses: np.ndarray, cfg: IrmConfig) -> Irm:
    """A map holding just these cells (its IK data are not read by the erosion)."""
    m = len(poses)
    grid = {
        "position_step": cfg.position_step,
        "yaw_step_deg": cfg.yaw_step_deg,
        "radius_min": cfg.radius_min,
        "radius_max": cfg.radius_max,
    }
    return Irm(
        poses=poses,
        counts=np.ones((m, 1), np.uint8),
        best_manipulability=np.zeros(m),
        best_q=np.zeros((m, 6)),
        sol_offsets=np.zeros(m + 1, np.int64),
        solutions=np.zeros((0, 6)),
        sol_grasp=np.zeros(0, np.int8),
        grasp_names=["g"],
        grid=grid,
        cells_total=m,
        key="test",
    )


def test_robust_cells_equal_a_brute_force_erosion_by_nearest_grid_pose():
    """The erosion, computed independently: each shifted base pose matched to the nearest pose
    of the whole grid by distance (yaw distance scaled to the position step) instead of by
    rounding codes, and looked up among the map's cells."""
    cfg = IrmConfig(position_step=0.05, yaw_step_deg=30.0, radius_min=0.7, radius_max=1.0)
    grid = grid_poses(cfg)
    rng = np.random.default_rng(7)
    cells = grid[rng.random(len(grid)) < 0.8]  # a map with holes
    noise = PoseNoiseModel(0.03, 0.2)  # 2 sigma: 4-6 cm and 16-23 deg, about one cell
    got = robust_cells(_map(cells, cfg), noise, 2.0)

    in_map = {tuple(np.round(c, 9)) for c in cells}
    scale = np.array([1.0, 1.0, cfg.position_step / np.deg2rad(cfg.yaw_step_deg)])
    expected = []
    for cell in cells:
        pose_BO = relative(cell, np.zeros(3))
        ok = True
        for d in noise.shifts(pose_BO, 2.0):
            shifted = relative(pose_BO + d, np.zeros(3))
            diff = grid - shifted
            diff[:, 2] = np.mod(diff[:, 2] + np.pi, 2 * np.pi) - np.pi
            nearest = grid[np.argmin(np.abs(diff * scale).max(axis=1))]
            # off the annulus (nearest grid pose farther than half a step): not in the map
            near = np.abs(diff * scale).max(axis=1).min() <= cfg.position_step / 2 + 1e-9
            ok &= near and tuple(np.round(nearest, 9)) in in_map
        expected.append(ok)
    expected = np.array(expected)
    assert 0 < expected.sum() < len(cells)  # the case is not trivial
    np.testing.assert_array_equal(got, expected)


def test_time_to_go_and_the_shaping_term_by_hand():
    """One target cell: X_OB = (1, 0, pi) in an object at (2, 3, pi/2) of W is the base pose
    (2, 4, -pi/2) of W. From (2, 4.5, 0): 0.5 m at 0.1 m/s = 5 s, pi/2 at 0.25 rad/s = 2 pi s;
    T is the larger. From (2, 4.2, -pi/2): 2 s."""
    to_go = RobustTimeToGo(np.array([[1.0, 0.0, math.pi]]), v_max=0.1, omega_max=0.25)
    obj = np.array([2.0, 3.0, math.pi / 2])
    assert np.allclose(compose(obj, to_go.cells[0]), [2.0, 4.0, -math.pi / 2])
    # 1e-12: a few roundings of numbers of order 10 (the poses' trigonometry and one division)
    assert to_go(np.array([2.0, 4.5, 0.0]), obj) == pytest.approx(2 * math.pi, abs=1e-12)
    assert to_go(np.array([2.0, 4.2, -math.pi / 2]), obj) == pytest.approx(2.0, abs=1e-12)

    shaping = ReachShaping(to_go, weight=0.5, gamma=0.9, tau_time=10.0, dt=1.5)
    shaping.reset(np.array([2.0, 4.5, 0.0]), obj)
    phi0, phi1 = -10.0 * 2 * math.pi / 1.5, -10.0 * 2.0 / 1.5
    term = shaping.step(np.array([2.0, 4.2, -math.pi / 2]), obj)
    assert term == pytest.approx(0.5 * (0.9 * phi1 - phi0), abs=1e-12)


def test_robust_cells_are_robust_for_the_environments_ground_truth_check(irm):
    """Cells the erosion keeps pass :meth:`PreGraspEnv.robust_here` (the IK set of the object
    and of its six +-2 sigma shifts, by the IK-set solver) with the object at random yaws.
    Measured: 297 of 300 such cells pass (the rest: grid rounding at the map's border); of
    300 cells it drops, 150 pass — the eroded set is a conservative inner part of the robust
    region, as a grid erosion by whole cells must be. 60 cells at >= 54: a machine whose
    collision queries round differently moves a border cell or two, not six."""
    from rl.envs import PreGraspEnv

    env = PreGraspEnv()
    mask = robust_cells(irm, env.scene.noise, 2.0)
    assert 0.6 < mask.mean() < 0.9  # erosion by about a cell keeps most of the map
    rng = np.random.default_rng(3)
    passed = 0
    for i in rng.choice(np.flatnonzero(mask), 60, replace=False):
        obj = (0.0, 0.0, float(rng.uniform(-np.pi, np.pi)))
        base = compose(np.array(obj), irm.poses[i])
        env.reset(options={"scene": Scene(0, tuple(base), obj, 1)})
        passed += env.robust_here(2.0)
    assert passed >= 54


def test_layer1_shaping_adds_a_telescoping_term_and_changes_nothing_else(irm):
    """(``irm``: the map the shaping reads, built into the cache once per session.)
    Shaped and unshaped layer 1 on the same scene and actions: the rewards differ by the
    ``reach`` term only, and the discounted sum of that term is C (gamma^N Phi(s_N) - Phi(s_0))
    (potential-based shaping telescopes, which is why it leaves the optimal policy alone)."""
    from rl.learn.config import TrainConfig
    from rl.registration import make_layer_env

    gamma, weight = 0.9, 2.0
    cfg = TrainConfig(gamma=gamma)
    base_kwargs = cfg.layer_env_kwargs(cfg.training_scenario(load_scenario()))
    plain = make_layer_env(1, **base_kwargs)
    shaped = make_layer_env(1, **{**base_kwargs, "reach_shaping": weight})
    assert plain.shaping is None and shaped.shaping is not None
    rng = np.random.default_rng(11)
    actions = rng.uniform(-1, 1, (25, 2))
    plain.reset(seed=5)
    shaped.reset(seed=5)
    scene = shaped.env.scene
    phi0 = shaped.shaping.potential(scene.base_pose, scene.object_pose)
    discounted, steps = 0.0, 0
    scale = shaped.env.rw.scale
    for a in actions:
        _, r0, t0, u0, _ = plain.step(a)
        _, r1, t1, u1, info = shaped.step(a)
        assert (t0, u0) == (t1, u1)
        reach = info["terms"]["reach"]
        # the two rewards are sums of the same terms but one: rounding of numbers of order 1
        assert r1 - r0 == pytest.approx(scale * reach, abs=1e-9)
        discounted += gamma**steps * reach
        steps += 1
        if t1 or u1:
            break
    phi_n = shaped.shaping.potential(scene.base_pose, scene.object_pose)
    expected = weight * (gamma**steps * phi_n - phi0)
    # terms of order 1e4 to 1e5 summed over <= 25 steps: 1e-6 relative is far above rounding
    assert discounted == pytest.approx(expected, rel=1e-9, abs=1e-6)

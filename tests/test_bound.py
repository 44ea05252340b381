"""The per-scene lower bound: a hand computation, never above any successful episode, and
attained within one control step by a brute-force search over driven paths."""

import dataclasses as dc
import math

import numpy as np
import pytest

from drake_mm.config import Scenario
from drake_mm.evaluation import EvaluationConfig, evaluate
from drake_mm.scenes import sample_scenes
from drake_mm.stepped import SteppedScene, integrate_unicycle
from optimization.bound import LowerBound


def _one_cell_irm(irm, pose, solution):
    """A copy of the IRM's layout holding a single cell (object frame pose, one solution)."""
    return dc.replace(
        irm,
        poses=np.array([pose], float),
        counts=np.array([[1, 0, 0]], np.uint8),
        best_manipulability=np.ones(1),
        best_q=np.array([solution], float),
        sol_offsets=np.array([0, 1]),
        solutions=np.array([solution], np.float32),
        sol_grasp=np.zeros(1, int),
    )


def test_bound_by_hand(irm):
    sc = Scenario()
    tucked = np.asarray(sc.arm.tucked)
    cell = (-1.0, 0.0, 0.0)
    lb = LowerBound(sc, _one_cell_irm(irm, cell, tucked))
    # 2 m straight ahead, already facing the cell: (2 - half-diagonal) / 0.1 m/s = 19.86 s,
    # i.e. 14 whole steps of 1.5 s = 21 s; the arm is already at the solution: no grasp time.
    b = lb.scene_bound(np.array([-3.0, 0.0, 0.0]), np.zeros(3))
    half = math.sqrt(2) * 0.01
    assert b.nav_time == pytest.approx(math.ceil((2.0 - half) / 0.1 / 1.5) * 1.5)
    assert b.manip_time == 0.0
    # The same distance but facing away: the turn by pi (minus half a yaw cell) bounds it.
    b = lb.scene_bound(np.array([-3.0, 0.0, np.pi]), np.zeros(3))
    turn = (np.pi - np.deg2rad(2.5)) / 0.25
    assert b.nav_time == pytest.approx(math.ceil(max(turn, (2 - half) / 0.1) / 1.5) * 1.5)


def test_bound_grasp_part_by_hand(irm):
    sc = Scenario()
    tucked = np.asarray(sc.arm.tucked)
    far = tucked + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.8])  # 0.8 rad of wrist 3 to go
    lb = LowerBound(sc, _one_cell_irm(irm, (-1.0, 0.0, 0.0), far))
    # One step away (0.1 m): in 1.5 s the wrist covers 0.75 of its 0.8 rad, 0.05 rad remain:
    # 2 sqrt(0.05 / 0.25) = 0.894 s < waiting one more step (1.5 s).
    b = lb.scene_bound(np.array([-1.1, 0.0, 0.0]), np.zeros(3))
    assert b.nav_time == pytest.approx(1.5)
    assert b.manip_time == pytest.approx(2 * math.sqrt(0.05 / 0.25))
    # The wrist's 2 pi-equivalent is used: 0.8 rad the other way round is the same pose.
    lb2 = LowerBound(sc, _one_cell_irm(irm, (-1.0, 0.0, 0.0), far - [0, 0, 0, 0, 0, 2 * np.pi]))
    assert lb2.scene_bound(np.array([-1.1, 0.0, 0.0]), np.zeros(3)).total_time == pytest.approx(
        b.total_time
    )


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory, irm):
    """Every registered method on the same scenes, ground truth and paper noise."""
    out = {}
    for noise in ("none", "paper"):
        cfg = EvaluationConfig(["ours", "ours-3j", "pbp", "mdi", "mni", "mnmm"], 16, 5, noise)
        d = tmp_path_factory.mktemp(f"bound-{noise}")
        out[noise] = (evaluate(cfg, Scenario(), d, progress=False), d)
    return out


@pytest.mark.parametrize("noise", ["none", "paper"])
def test_no_successful_episode_beats_its_bound(evaluated, noise):
    import csv

    summary, d = evaluated[noise]
    with open(d / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 16 * 6
    checked = 0
    for r in rows:
        bound = float(r["bound_total_time"])
        assert bound > 0 and float(r["bound_nav_time"]) % 1.5 == pytest.approx(0, abs=1e-9)
        if r["success"] == "1":
            assert float(r["total_time"]) >= bound - 1e-9, r
            assert float(r["nav_time"]) >= float(r["bound_nav_time"]) - 1e-9, r
            checked += 1
    assert checked > 60
    assert summary["bound"]["episodes"] == 16
    for m in summary["methods"].values():
        assert m["ratio_to_bound"]["mean"] >= 1.0


def test_learned_policy_episodes_never_beat_the_bound_on_many_scenes(tmp_path, irm):
    cfg = EvaluationConfig(["ours"], 120, 11, "paper")
    s = evaluate(cfg, Scenario(), tmp_path, progress=False)
    assert s["methods"]["ours"]["ratio_to_bound"]["mean"] >= 1.0
    import csv

    with open(tmp_path / "episodes.csv") as f:
        for r in csv.DictReader(f):
            if r["success"] == "1":
                assert float(r["total_time"]) >= float(r["bound_total_time"]) - 1e-9


def _brute_force_steps(station, solver, scene, max_steps: int) -> int | None:
    """Fewest whole steps in which a two-arc drive (constant (v, omega) for n1 steps, then
    another constant command) ends, without touching the table, at a base pose whose IK set
    for the true object is non-empty. Independent of the IRM: IK sets from the solver."""
    sc = station.scenario
    v_max, w_max, dt = sc.base.v_max, sc.base.omega_max, sc.control.dt
    omegas = np.linspace(-w_max, w_max, 11)
    speeds = v_max * np.array([0.0, 0.5, 1.0])
    sim = SteppedScene(station)
    for K in range(1, max_steps + 1):
        for n1 in range(K + 1):
            for w1 in omegas:
                mid = integrate_unicycle(np.asarray(scene.base_pose), v_max, w1, n1 * dt)
                for w2 in omegas:
                    for v2 in speeds:
                        end = integrate_unicycle(mid, v2, w2, (K - n1) * dt)
                        if np.hypot(end[0], end[1]) > 1.5:
                            continue
                        if solver.count(end, scene.object_pose) == 0:
                            continue
                        sim.reset(scene)
                        ok = True
                        for k in range(K):
                            v, w = (v_max, w1) if k < n1 else (v2, w2)
                            if sim.step(v, w).collided:
                                ok = False
                                break
                        if ok:
                            return K
    return None


def test_bound_is_attained_within_one_step_by_brute_force(station, irm):
    from drake_mm.ik_set import IkSetSolver

    solver = IkSetSolver(station)
    lb = LowerBound(station.scenario, irm)
    dt = station.scenario.control.dt
    for scene in sample_scenes(station.scenario.sampler, 3, 21):
        b = lb.scene_bound(np.asarray(scene.base_pose), np.asarray(scene.object_pose))
        assert b.manip_time == 0.0  # a 15 s drive leaves the arm time for any joint travel
        k_bound = round(b.nav_time / dt)
        found = _brute_force_steps(station, solver, scene, k_bound + 1)
        assert found is not None, f"no path within {k_bound + 1} steps for scene {scene}"
        assert k_bound <= found <= k_bound + 1

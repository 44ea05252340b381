"""Fig. 6: end-effector poses at T_M - x, checked against an independent replay of the episode
with Drake's forward kinematics."""

import json
from pathlib import Path

import numpy as np
import pytest

from drake_mm.config import Scenario
from drake_mm.kinematics import Kinematics
from drake_mm.scenes import sample_scenes
from drake_mm.se2 import planar_to_matrix
from rl.envs import PreGraspEnv
from rl.policy import DEFAULT_POLICY_3J, LayeredPolicy, run_policy_episode
from rl.repro.fig6 import BACK, collect, fig6, summarise


@pytest.fixture(scope="module")
def policy():
    return LayeredPolicy(DEFAULT_POLICY_3J)


def test_poses_at_tm_minus_x_match_a_replay(policy):
    sc = Scenario()
    data = collect(policy, sc, 6, seed=4, progress=False)
    assert data["used"] >= 4
    assert data["p_OT"].shape == (data["used"], BACK + 1, 3)
    # Replay the first scene by hand: arm configurations per step, FK at the final base pose.
    env = PreGraspEnv(sc, arm_joints=3)
    kin = Kinematics(env.station)
    scene = sample_scenes(sc.sampler, 6, 4)[0]
    obs, _ = env.reset(options={"scene": scene})
    arms = [env.scene.q_arm.copy()]
    while True:
        obs, _, term, trunc, info = env.step(policy.act(obs))
        arms.append(env.scene.q_arm.copy())
        if term or trunc:
            break
    assert info["success"] and info["grasped"]  # scene 0 is used, so it is row 0
    np.testing.assert_array_equal(arms[-1], arms[-2])  # the grasp step moves nothing
    arms = arms[:-1]
    assert len(arms) >= BACK + 1
    X_WO = env.station.X_WTop.GetAsMatrix4() @ planar_to_matrix(env.scene.object_pose)
    for x in range(BACK + 1):
        X_WT = kin.fk(env.scene.base_pose, arms[-1 - x]).X_WT
        p_OT = (np.linalg.inv(X_WO) @ X_WT)[:3, 3]
        np.testing.assert_allclose(data["p_OT"][0, x], p_OT, atol=1e-9)
    # x = 0 is the actual grasp: its remaining grasp time is the episode's manipulation time.
    row = run_policy_episode(env, policy, scene)
    assert data["grasp_time"][0, 0] == pytest.approx(row["manip_time"])
    s = summarise(data)
    assert len(s["tcp_to_target_m"]) == BACK + 1 and s["used"] == data["used"]


def test_fig6_writes_the_png_and_its_numbers(policy, tmp_path):
    rec = fig6({"a": DEFAULT_POLICY_3J, "b": DEFAULT_POLICY_3J}, Scenario(), tmp_path, 4, 4, False)
    assert (tmp_path / "fig6.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "fig6.json").read_text())
    assert saved == json.loads(json.dumps(rec))
    assert saved["policies"]["a"]["grasp_time_s"] == saved["policies"]["b"]["grasp_time_s"]
    # The shipped policy is named as the project names it, not by this machine's path to it.
    expected = DEFAULT_POLICY_3J.resolve().relative_to(Path(__file__).resolve().parents[1])
    assert saved["policies"]["a"]["folder"] == str(expected)


def test_progress_in_a_log_is_plain_lines(policy, capsys):
    collect(policy, Scenario(), 10, seed=4, progress=True)  # pytest's stderr is no terminal
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("fig6:")]
    assert len(lines) == 10 and lines[-1].startswith("fig6: 10/10 episodes (100 %)")

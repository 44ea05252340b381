"""The shipped layered policies (results/policy: ``ours``, results/policy-3j: ``ours-3j``) on
fresh scenes with the paper's noise: neither the training, validation nor evaluation seeds."""

import numpy as np
import pytest

from drake_mm.config import Scenario
from drake_mm.evaluation import EvaluationConfig, evaluate
from drake_mm.execution import NO_RULES
from drake_mm.scenes import sample_scenes
from rl.envs import PreGraspEnv
from rl.execution import policy_rules, supervised
from rl.learn.config import EVAL_SEED
from rl.policy import DEFAULT_POLICY, DEFAULT_POLICY_3J, LayeredPolicy, run_policy_episode

FRESH_SEED = EVAL_SEED + 777


@pytest.fixture(scope="module", params=[(DEFAULT_POLICY, 6), (DEFAULT_POLICY_3J, 3)])
def shipped(request):
    folder, n = request.param
    return LayeredPolicy(folder), n


def test_shipped_policies_succeed_on_fresh_scenes(shipped):
    policy, n = shipped
    assert policy.arm_joints == n
    scenario = Scenario()
    scenes = sample_scenes(scenario.sampler, 150, FRESH_SEED)
    # As registered: ``ours`` (six joints) under the rules of its training record (pi_grasp
    # decides the grasps, the check may veto one, a base stopped where it passes grasps),
    # ``ours-3j`` as in the paper.
    rules = policy_rules(policy.folder, scenario) if n == 6 else NO_RULES
    assert n == 3 or (rules.stall_grasp and not rules.eager_grasp)
    env = supervised(PreGraspEnv(scenario, 1.0, arm_joints=n), rules)
    rows = [run_policy_episode(env, policy, s) for s in scenes]
    success = np.mean([r["success"] for r in rows])
    # The target for ours is 97 % on fresh scenes. Measured: ours 100 % on these 150
    # scenes (99.4 % on 500 of seed 777); ours-3j 98.1 % on the 2000 evaluation scenes.
    assert success >= (0.97 if n == 6 else 0.9), [r["failure"] for r in rows if not r["success"]]
    ok = [r for r in rows if r["success"]]
    assert all(r["nav_time"] > 0 and r["manip_time"] >= 0 for r in ok)


def test_ours_grasps_every_object_with_ground_truth():
    """Sec. VI-D: with ground truth every method grasps every object. ``ours`` once ended 23 of
    the report's 200 ground-truth scenes without a grasp: the base lookahead held the base at a
    pose where the check passes, and the deterministic pi_grasp, on an observation that no
    longer changed, scored the same below tau_grasp to the horizon. ``stall_grasp`` (deployed
    on top of a policy trained under rules) ends that standstill in a grasp."""
    import dataclasses as dc

    scenario = Scenario()
    policy = LayeredPolicy(DEFAULT_POLICY)
    rules = policy_rules(policy.folder, scenario)
    # The first 50 scenes of the report's seed held three standstills of the policy shipped
    # until 2026-12-25 (scenes 5, 41, 42) and hold one of today's (43).
    scenes = sample_scenes(scenario.sampler, 50, 0)
    rows = {}
    for stall in (False, True):
        env = PreGraspEnv(scenario, 0.0, arm_joints=6)
        env = supervised(env, dc.replace(rules, stall_grasp=stall))
        rows[stall] = [run_policy_episode(env, policy, s) for s in scenes]
    assert all(r["success"] for r in rows[True]), [r["failure"] for r in rows[True]]
    stood = [i for i, r in enumerate(rows[False]) if not r["success"]]
    # Measured with the policy shipped on 2026-12-25 (seed 61): without the rule scene 43 ends
    # at the horizon; with it that is a grasp the rule fired. It fires in three more (1, 19,
    # 29: a base stopped where the check passes, each 1.5-4.1 s sooner than pi_grasp's own
    # grasp there); every other episode is the same. (The policy before: 5, 41, 42, 47, and 30.)
    fired = {i for i, r in enumerate(rows[True]) if r["grasp_by"] == "rule"}
    assert set(stood) <= fired and len(fired) <= len(scenes) // 10
    keys = ("success", "steps", "total_time", "grasp_by", "final_x", "final_y", "final_theta")
    for i in set(range(len(scenes))) - fired:  # the same episode, step for step
        assert [rows[True][i][k] for k in keys] == [rows[False][i][k] for k in keys], i


def test_composite_policy_actions_are_in_range(shipped):
    policy, n = shipped
    env = PreGraspEnv(arm_joints=n)
    obs, _ = env.reset(seed=0)
    a = policy.act(obs)
    assert a.shape == (3 + n,) and np.all(np.abs(a) <= 1.0)


def test_six_joint_policy_pre_positions_the_wrists():
    """The point of the six-joint arm layer: less grasp time left than the paper's variant."""
    scenario = Scenario()
    scenes = sample_scenes(scenario.sampler, 40, FRESH_SEED + 1)
    manip = {}
    for pol, k in ((LayeredPolicy(DEFAULT_POLICY), 6), (LayeredPolicy(DEFAULT_POLICY_3J), 3)):
        env = PreGraspEnv(scenario, arm_joints=k)
        rows = [run_policy_episode(env, pol, s) for s in scenes]
        manip[k] = np.mean([r["manip_time"] for r in rows if r["success"]])
    assert manip[6] < 0.7 * manip[3], manip  # 2000 scenes: 3.80 s vs 7.66 s


@pytest.mark.slow
def test_shipped_ours_beats_mnmm_on_fresh_scenes(tmp_path):
    cfg = EvaluationConfig(["ours", "mnmm"], 300, FRESH_SEED, "paper", workers=2)
    s = evaluate(cfg, Scenario(), tmp_path, progress=False)
    ours, mnmm = s["methods"]["ours"], s["methods"]["mnmm"]
    assert ours["success_rate"] >= 0.97
    assert ours["total_time"]["mean"] < mnmm["total_time"]["mean"]

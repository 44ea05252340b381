"""The Drake-backed gymnasium environment and its layer wrappers."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from drake_mm.config import Scenario
from drake_mm.ik_set import IkSetSolver
from drake_mm.scenes import Scene
from drake_mm.timing import grasp_time, toppra_joint_motion_time
from rl.envs import ENV_ID, PreGraspEnv, obs_from_pose
from rl.registration import LAYER_ENV_IDS, register_envs

#: Hand computations of the acceleration-limited arm: a few IEEE +, *, / (no transcendental
#: functions, which differ across CPUs) on angles below 2 pi, so rounding stays below ~1e-14
#: rad; 1e-12 leaves a 100x margin and is still 1e9 x smaller than any modelling error.
HAND_TOL = 1e-12


def _a(env, v=0.0, w=0.0, arm=None, grasp=-1.0):
    """A normalised full action of ``env`` (its n arm joints): base, arm, grasp score."""
    n = len(env.unwrapped.arm_joints)
    a = np.zeros(n)
    if arm is not None:
        a[: len(arm)] = arm
    return np.r_[v, w, a, grasp]


def _straight(obs):  # a frozen base policy: full speed ahead, no turn
    return np.array([1.0, 0.0])


def _never(obs):  # a frozen grasp policy that never grasps
    return np.array([-1.0])


@pytest.fixture(scope="module", autouse=True)
def registered():
    register_envs()
    register_envs()  # idempotent


@pytest.mark.parametrize("n", [6, 3])
def test_registered_env_passes_both_checkers(n):
    env = gym.make(ENV_ID, arm_joints=n)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(PreGraspEnv(arm_joints=n), warn=True)
    assert env.unwrapped.observation_space.shape == (4 + n,)
    assert env.unwrapped.action_space.shape == (3 + n,)


def test_arm_joints_must_be_3_or_6():
    with pytest.raises(ValueError, match="arm_joints must be 3 or 6"):
        PreGraspEnv(arm_joints=4)


@pytest.mark.parametrize("n", [6, 3])
@pytest.mark.parametrize(
    "layer,kwargs",
    [
        (1, {}),
        (2, {"pi_base": _straight}),
        (3, {"pi_base": _straight, "pi_grasp": _never}),
    ],
)
def test_layer_envs_pass_both_checkers(layer, kwargs, n):
    env = gym.make(LAYER_ENV_IDS[layer], arm_joints=n, **kwargs)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    assert env.unwrapped.observation_space.shape == {1: (4,), 2: (6,), 3: (7 + n,)}[layer]
    assert env.unwrapped.action_space.shape == {1: (2,), 2: (1,), 3: (n,)}[layer]


def test_same_seed_same_episode():
    def rollout():
        env = PreGraspEnv()
        env.action_space.seed(3)
        obs, _ = env.reset(seed=11)
        out = [obs]
        for _ in range(25):
            a = env.action_space.sample()
            a[-1] = -1.0
            obs, r, term, trunc, _ = env.step(a)
            out.append(np.r_[obs, r])
            if term or trunc:
                break
        return np.concatenate(out)

    np.testing.assert_array_equal(rollout(), rollout())


def test_horizon_is_truncation_and_nan_action_is_an_error():
    env = PreGraspEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(_a(env, np.nan))
    with pytest.raises(ValueError, match="9 finite numbers"):
        env.step(np.zeros(6))
    steps = 0
    while True:
        # Turn in place, never grasp: no collision, so only the horizon ends the episode.
        _, _, term, trunc, info = env.step(_a(env, -1.0, 1.0))
        steps += 1
        if term or trunc:
            break
    assert trunc and not term and steps == env.horizon
    assert info["terms"]["no_grasp"] == env.rw.no_grasp_penalty


def _env_at(base_pose, q_arm=None, noise=0.0, n=6):
    env = PreGraspEnv(noise_scale=noise, arm_joints=n)
    scene = Scene(0, tuple(base_pose), (0.0, 0.0, 0.4), seed=1)
    env.reset(options={"scene": scene})
    if q_arm is not None:
        env.scene.reset(scene, q_arm=np.asarray(q_arm))
    return env


def test_base_reward_terms_match_eq_2():
    env = _env_at((-1.3, 0.05, 0.0))
    rw = env.rw
    solver = IkSetSolver(env.station)
    # Drive forward 1.5 s at v = 0.1 (a0 = 1) while turning at 0.125 rad/s (a1 = 0.5).
    d0 = np.hypot(-1.3, 0.05)
    _, reward, term, _, info = env.step(_a(env, 1.0, 0.5))
    th = 0.125 * 1.5
    x = -1.3 + 0.1 / 0.125 * np.sin(th)
    y = 0.05 - 0.1 / 0.125 * (np.cos(th) - 1.0)
    d1 = np.hypot(x, y)
    n_ik = solver.compute((x, y, th), (0.0, 0.0, 0.4), reasons=False).count
    t = info["terms"]
    assert t["approach"] == pytest.approx(rw.alpha1 * (d0 - d1), rel=1e-9)
    assert t["ik"] == rw.alpha3 * n_ik and info["ik_count"] == n_ik
    assert t["time"] == -rw.tau_time and t["collision"] == 0.0
    assert reward == pytest.approx(rw.scale * sum(t.values()))
    assert not term


def test_collision_with_the_table_is_alpha2_and_terminates():
    env = _env_at((1.0, 0.0, np.pi))
    _, _, term, _, info = env.step(_a(env, 1.0))
    assert term and info["collided"] and "base-table" in info["categories"]
    assert info["terms"]["collision"] == env.rw.alpha2
    assert info["terms"]["ik"] == 0.0


def _brute_force_gap(q, sols, joints):
    """Eq. (6)'s gap over every 2 pi-shift of every solution joint within +-2 pi (the elbow,
    which cannot pass +-pi, unshifted)."""
    best = np.inf
    for s in sols:
        worst = 0.0
        for j in joints:
            if j == 2:
                worst = max(worst, abs(s[j] - q[j]))
                continue
            shifts = [
                s[j] + 2 * np.pi * k for k in (-1, 0, 1) if abs(s[j] + 2 * np.pi * k) <= 2 * np.pi
            ]
            worst = max(worst, min(abs(x - q[j]) for x in shifts))
        best = min(best, worst)
    return best


@pytest.mark.parametrize("n", [6, 3])
def test_grasp_rewards_match_eqs_4_and_6(n):
    q = np.array([2.9, -1.2, 0.6, -1.0, -1.5, -1.7])
    env = _env_at((-0.95, 0.0, 0.0), q_arm=q, n=n)
    sols = IkSetSolver(env.station).compute((-0.95, 0.0, 0.0), (0.0, 0.0, 0.4)).all_solutions()
    assert len(sols) > 0
    _, _, term, _, info = env.step(_a(env, grasp=1.0))  # (1 + 1) / 2 > 0.8: grasp
    rw = env.rw
    gap = _brute_force_gap(q, sols, range(n))
    assert term and info["grasped"] and info["success"]
    assert info["terms"]["grasp_ik"] == rw.alpha4 * len(sols)
    assert info["terms"]["arm_grasp"] == pytest.approx(rw.alpha5 / (1 + gap))
    # The grasp time is taken to the nearest 2 pi-equivalent, which Toppra confirms.
    g = grasp_time(q, sols)
    assert info["manip_time"] == pytest.approx(g.time)
    assert g.time == pytest.approx(toppra_joint_motion_time(q, g.target), rel=0.01)
    # A grasp score just below tau_grasp is not a grasp.
    env2 = _env_at((-0.95, 0.0, 0.0), n=n)
    _, _, _term2, _, info2 = env2.step(_a(env2, grasp=2 * 0.79 - 1))
    assert not info2["grasped"]


def test_six_joint_action_moves_the_wrists_at_their_own_limits():
    sc = Scenario()
    from drake_mm.config import load_scenario

    authors = load_scenario(scenario_name="authors-limits")
    for scenario, wrist_speed in ((sc, 0.5), (authors, 1.0)):
        env = PreGraspEnv(scenario, noise_scale=0.0)
        env.reset(options={"scene": Scene(0, (3.0, 0.0, 0.0), (0.0, 0.0, 0.4), seed=1)})
        q0 = env.scene.q_arm.copy()
        # Full speed on wrist 3 only (the tucked arm rotates its flange in place).
        env.step(_a(env, -1.0, 0.0, arm=[0, 0, 0, 0, 0, 1.0]))
        dq = env.scene.q_arm - q0
        assert dq[5] == pytest.approx(wrist_speed * sc.control.dt)
        np.testing.assert_allclose(dq[:5], 0.0)


def test_arm_self_collision_is_alpha6():
    # Elbow folding from the upright arm ends in an arm-self collision (see test_stepped).
    q = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
    env = _env_at((3.0, 0.0, 0.0), q_arm=q)
    info = {}
    for _ in range(8):
        _, _, term, _, info = env.step(_a(env, -1.0, 0.0, arm=[0, 0, 1.0]))
        if term:
            break
    assert info["collided"] and info["terms"]["arm_collision"] == env.rw.alpha6


def test_observation_is_the_noisy_object_pose_in_the_base_frame():
    env = _env_at((2.5, 0.0, np.pi), noise=0.0)
    obs, *_ = env.step(_a(env, -1.0))
    np.testing.assert_allclose(obs[:4], obs_from_pose(env.object_in_base()), atol=1e-6)
    np.testing.assert_allclose(obs[4:], env.scene.q_arm, atol=1e-6)


def test_works_under_subproc_vec_env():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(
        lambda: PreGraspEnv(Scenario()),
        n_envs=2,
        seed=0,
        vec_env_cls=SubprocVecEnv,
        vec_env_kwargs={"start_method": "spawn"},
    )
    try:
        obs = venv.reset()
        assert obs.shape == (2, 10)
        for _ in range(3):
            obs, rewards, _dones, infos = venv.step(np.tile([1.0, 0] + [0] * 6 + [-1.0], (2, 1)))
        assert rewards.shape == (2,) and "terms" in infos[0]
    finally:
        venv.close()


def test_wait_term_only_where_the_grasp_would_have_succeeded_robustly():
    # At a valid base pose (|IK| > 0 for the true object), driving on costs tau_time in "wait"
    # once the pose before was valid too (here: from the second step standing still on).
    env = _env_at((-0.95, 0.0, 0.0))
    assert env.ik_count() > 0
    waits = [env.step(_a(env, -1.0))[4]["terms"]["wait"] for _ in range(3)]  # v = 0: stay
    assert waits == [0.0, -env.rw.tau_time, -env.rw.tau_time]
    # Far from the table nothing could have been grasped: no wait term, only the time term.
    env = _env_at((2.8, 0.0, np.pi))
    _, _, _, _, info = env.step(_a(env, 1.0))
    assert info["terms"]["wait"] == 0.0 and info["terms"]["time"] == -env.rw.tau_time
    # Layer 2 of the shipped policy includes it, the paper's layer 2 does not.
    from rl.layers import GraspLayerEnv

    assert "wait" in GraspLayerEnv(env, _straight, wait_penalty=True).terms
    assert "wait" not in GraspLayerEnv(env, _straight).terms


def test_step_info_dict_is_dataclasses_asdict():
    import dataclasses as dc

    env = PreGraspEnv()
    env.reset(seed=3)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    assert info == dc.asdict(env.last_info)
    info["terms"]["approach"] = 1e9  # the returned containers are the caller's own
    info["categories"].append("x")
    assert env.last_info.terms["approach"] != 1e9 and "x" not in env.last_info.categories


def test_registered_layer_envs_are_the_ones_training_builds():
    """gym.make of each layer with a policy folder builds what ``drake-mm train`` builds with
    its default configuration (one factory): the same rules, wait penalty, BP-Net reward."""
    from rl.bpnet import BpNet
    from rl.learn.config import TrainConfig
    from rl.learn.pipeline import make_layer_env as training_env
    from rl.policy import DEFAULT_POLICY
    from rl.policy_io import load_layer_policy

    cfg = TrainConfig()
    lower = {k: load_layer_policy(DEFAULT_POLICY / f"layer{k}") for k in (1, 2)}
    lower["bpnet"] = BpNet.load(DEFAULT_POLICY / "bpnet")
    for layer, env_id in LAYER_ENV_IDS.items():
        made = gym.make(env_id, policy=str(DEFAULT_POLICY)).unwrapped
        trained = training_env(layer, cfg.training_scenario(Scenario()), cfg, lower)
        assert type(made) is type(trained)
        assert made.terms == trained.terms  # layer 2: wait and veto penalties as in training
        assert made.env.rw == trained.env.rw  # alpha2 x alpha2_scale as in training
        assert made.env.rw.alpha2 == cfg.alpha2_scale * Scenario().rewards.alpha2
        for lever in ("reach_sigmas", "wait_sigmas", "grasp_success", "veto_penalty"):
            assert getattr(made, lever, None) == getattr(trained, lever, None), lever
        assert made.env.rules == trained.env.rules
        assert (getattr(made, "bpnet", None) is None) == (getattr(trained, "bpnet", None) is None)
        # The same episode: same observations and rewards under the same actions.
        a, b = [], []
        for env, out in ((made, a), (trained, b)):
            obs, _ = env.reset(seed=5)
            for _ in range(4):
                obs, r, term, trunc, _ = env.step(np.zeros(env.action_space.shape))
                out.append(np.r_[obs, r])
                if term or trunc:
                    break
        np.testing.assert_array_equal(np.concatenate(a), np.concatenate(b))
    with pytest.raises(ValueError, match="needs its frozen lower-layer policies"):
        gym.make(LAYER_ENV_IDS[2])


def test_an_accel_limited_arm_brakes_before_the_grasp_motion_and_that_time_counts():
    """``control.arm_dynamics: accel_limited``: the grasp's manipulation time is the braking
    time (|qdot| / a, by hand) plus the grasp motion planned from where the arm came to rest
    (the braking distance qdot^2 / (2 a) by hand, the motion by the planner)."""
    from drake_mm.config import load_scenario
    from drake_mm.grasp_motion import GraspMotionPlanner

    sc = load_scenario(scenario_text="{control: {arm_dynamics: accel_limited}}")
    env = PreGraspEnv(sc)
    base, obj = (-0.8, 0.0, -np.pi / 2), (0.0, 0.0, 0.3)
    env.reset(options={"scene": Scene(0, base, obj, 3)})
    q0 = env.scene.q_arm.copy()
    still = np.r_[-1.0, 0.0, np.zeros(6), -1.0]
    turn_wrist = still.copy()
    turn_wrist[7] = 1.0  # wrist 3 at +0.5 rad/s: after 1.5 s of ramp, 0.375 rad/s
    _, _, term, _, info = env.step(turn_wrist)
    assert not term
    grasp = still.copy()
    grasp[-1] = 1.0
    _, _, term, _, info = env.step(grasp)
    assert term and info["success"]
    braked = q0.copy()
    braked[5] += 0.28125 + 0.375**2 / (2 * 0.25)
    motion = GraspMotionPlanner(env.station).plan(base, obj, braked)
    assert info["manip_time"] == pytest.approx(0.375 / 0.25 + motion.time, abs=1e-9)
    np.testing.assert_allclose(env.decision_arm[5], q0[5] + 0.28125, atol=HAND_TOL)

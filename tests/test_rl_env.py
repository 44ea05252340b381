"""The Drake-backed gymnasium environment and its layer wrappers."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from drake_mm.config import Scenario
from drake_mm.ik_set import IkSetSolver
from drake_mm.scenes import Scene
from drake_mm.stepped import integrate_unicycle
from drake_mm.timing import grasp_time, toppra_joint_motion_time
from rl.envs import ENV_ID, LOOKAHEAD_GRID, SERVO_FRACTIONS, PreGraspEnv, obs_from_pose
from rl.registration import LAYER_ENV_IDS, register_envs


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


def test_grasp_check_at_zero_noise_carries_out_exactly_the_grasps_that_succeed():
    # Base poses on a line toward the object: the far ones have an empty IK set, the near ones
    # not (checked independently with the IK-set solver on the true object pose).
    solver = IkSetSolver(PreGraspEnv(noise_scale=0.0).station)
    outcomes = set()
    for x in np.linspace(-0.9, -1.5, 7):
        pose = (x, 0.05, 0.1)
        valid = solver.compute(pose, (0.0, 0.0, 0.4), reasons=False).count > 0
        outcomes.add(valid)
        checked = _env_at(pose)
        checked.grasp_check = True
        plain = _env_at(pose)
        arm = [0.5, -0.3, 0.2, 0.0, 0.0, 0.1]
        _, _, term, _, info = checked.step(_a(checked, 0.5, 0.2, arm=arm, grasp=1.0))
        assert info["grasped"] == valid == info["success"] == term
        assert info["grasp_vetoed"] == (not valid)
        if not valid:
            # A vetoed grasp is a driving step with the same a_base and the arm held still.
            plain.step(_a(plain, 0.5, 0.2, grasp=-1.0))
            np.testing.assert_allclose(checked.scene.base_pose, plain.scene.base_pose)
            np.testing.assert_allclose(checked.scene.q_arm, plain.scene.q_arm)
    assert outcomes == {True, False}


def test_grasp_check_margin_is_in_noise_standard_deviations():
    from drake_mm.se2 import compose

    env = _env_at((-0.95, 0.0, 0.0), noise=1.0)
    assert env.ik_count() > 0
    # Paper noise at ~1 m (1 cm, 0.01 rad): the estimate and its 2-sigma shifts all have IK.
    assert env.grasp_is_robust()
    est = env._obs_pose
    s_xy, s_yaw = env.scene.noise.sigmas(np.hypot(est[0], est[1]))
    base = env.scene.base_pose
    for axis, s in ((0, s_xy), (1, s_xy), (2, s_yaw)):
        for sign in (-1, 1):
            shifted = est + sign * 2.0 * s * np.eye(3)[axis]
            assert env.solver.compute(base, compose(base, shifted), reasons=False).count > 0
    # A margin of 100 sigma (1 m at this distance) puts a shifted object out of reach.
    assert not env.grasp_is_robust(sigmas=100.0)
    # Ground truth: no shifts, the check is the true IK set.
    gt = _env_at((-0.95, 0.0, 0.0), noise=0.0)
    assert gt.grasp_is_robust(sigmas=100.0)


def test_a_stopped_base_grasps_where_the_check_passes():
    for pose, valid in (((-0.95, 0.0, 0.0), True), ((-1.6, 0.0, 0.0), False)):
        for stall in (True, False):
            env = _env_at(pose)
            env.grasp_check, env.stall_grasp = True, stall
            assert (env.ik_count() > 0) == valid
            # v = 0 (a_base[0] = -1), no turn, pi_grasp says no: the base stands still.
            _, _, term, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
            assert not term and not info["grasp_on_stall"]  # one step to see it stopped
            _, _, term, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
            assert info["grasp_on_stall"] == info["grasped"] == term == (stall and valid)
            if term:
                assert info["success"] and info["manip_time"] > 0
    # A base still moving (10 cm per step) does not count as stopped.
    env = _env_at((-1.3, 0.0, 0.0))
    env.grasp_check = env.stall_grasp = True
    for _ in range(2):
        _, _, _, _, info = env.step(_a(env, 1.0, 0.0, grasp=-1.0))
        assert not info["grasp_on_stall"]


def test_eager_grasp_takes_the_first_pose_where_the_check_passes():
    """Driving straight at the object with pi_grasp saying no: the eager env grasps at the
    first base pose where the robust check (tested above) passes, and not one step earlier."""
    for noise in (0.0, 1.0):
        env = _env_at((-1.9, 0.0, 0.0), noise=noise)
        env.grasp_check = env.eager_grasp = True
        robust_before = []
        for _ in range(env.horizon):
            robust_before.append(env.grasp_is_robust())
            _, _, term, trunc, info = env.step(_a(env, 0.0, 0.0, grasp=-1.0))
            if term or trunc:
                break
        assert info["grasp_eager"] and info["grasped"] and info["success"], info
        # The check failed at every earlier pose (the base drove on) and passed at this one.
        assert robust_before[-1] and not any(robust_before[:-1])
        assert len(robust_before) > 1  # it started out of reach
        assert info["manip_time"] >= 0


def _servo_env(pose, noise, servo=True, lookahead=False):
    env = _env_at(pose, noise=noise)
    env.grasp_check = env.eager_grasp = True
    env.final_servo, env.base_lookahead = servo, lookahead
    return env


def _path_collides(env, v, w, qdot) -> bool:
    """Whether the straight arm path under (v, w, qdot) from here collides, at the collision
    substeps, with the object at the estimate or at any of its shifts (checked on a separate
    solver of the same station)."""
    sim, solver = env.scene, IkSetSolver(env.station)
    for k in range(1, sim.substeps + 1):
        t = sim.dt * k / sim.substeps
        pose = integrate_unicycle(sim.base_pose, v, w, t)
        q = np.clip(sim.q_arm + qdot * t, env.station.arm_lower, env.station.arm_upper)
        if any(solver.in_collision(pose, o, q) for o in env.estimate_and_shifts()):
            return True
    return False


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_final_servo_heads_for_the_grasp_on_the_predicted_last_step(noise):
    """Driving straight in with pi_arm still: on the step after which the robust check is
    predicted to pass, the arm moves toward the fastest IK solution for the estimate at the
    predicted pose (the largest free fraction of the one-step servo), and on no other step;
    the episode then grasps sooner after the base stops than without the servo."""
    env = _servo_env((-1.9, 0.0, 0.0), noise)
    st, sim = env.station, env.scene
    v = 0.5 * env.scenario.base.v_max  # a_v = 0
    servoed = 0
    for _ in range(env.horizon):
        q0 = sim.q_arm.copy()
        pred = integrate_unicycle(sim.base_pose, v, 0.0, sim.dt)
        predicted = not env.grasp_is_robust() and env.grasp_is_robust(base_pose=pred)
        expected = None
        if predicted:
            sols = env.ik_solutions(pred, env.estimate_and_shifts()[0])
            target = grasp_time(q0, sols, env.v_arm, env.a_arm, st.arm_lower, st.arm_upper).target
            full = np.clip((target - q0) / sim.dt, -env.v_arm, env.v_arm)
            free = [f for f in SERVO_FRACTIONS if not _path_collides(env, v, 0.0, f * full)]
            if free:
                expected = (max(free), q0 + max(free) * full * sim.dt)
        _, _, term, trunc, info = env.step(_a(env, 0.0, 0.0, grasp=-1.0))
        if term or trunc:
            break
        if expected is None:
            assert info["arm_servo"] == 0.0 and np.array_equal(sim.q_arm, q0)
        else:
            servoed += 1
            assert info["arm_servo"] == expected[0]
            np.testing.assert_allclose(sim.q_arm, expected[1], atol=1e-12)
    assert servoed >= 1 and info["grasp_eager"] and info["success"], info
    plain = _servo_env((-1.9, 0.0, 0.0), noise, servo=False)
    for _ in range(plain.horizon):
        _, _, term, trunc, plain_info = plain.step(_a(plain, 0.0, 0.0, grasp=-1.0))
        if term or trunc:
            break
    assert plain_info["nav_time"] == info["nav_time"]  # the same drive, the arm apart
    assert info["manip_time"] < plain_info["manip_time"]


def _left_after_servo(env, end):
    """Grasp time a full one-step servo toward ``end`` leaves (hand computation)."""
    st, sim = env.station, env.scene
    sols = env.ik_solutions(end, env.estimate_and_shifts()[0])
    lim = (env.v_arm, env.a_arm, st.arm_lower, st.arm_upper)
    q = sim.q_arm
    step = np.clip((grasp_time(q, sols, *lim).target - q) / sim.dt, -env.v_arm, env.v_arm)
    return grasp_time(q + step * sim.dt, sols, *lim).time


def test_base_lookahead_takes_the_command_leaving_the_least_grasp_time():
    """In front of the object, pi_base says "stop": the lookahead drives, among the grid
    commands whose end pose passes the check (brute force over the whole grid here), to the one
    that leaves the servoed arm the least grasp time, and the next step grasps; a base far away
    keeps its command."""
    env = _servo_env((-1.3, 0.0, 0.0), 1.0, lookahead=True)
    sim, sc = env.scene, env.scenario
    assert not env.grasp_is_robust()
    start = sim.base_pose.copy()
    ok = []
    for a_v in np.linspace(-1, 1, LOOKAHEAD_GRID[0]):
        for a_w in np.linspace(-1, 1, LOOKAHEAD_GRID[1]):
            vc, wc = (a_v + 1) / 2 * sc.base.v_max, a_w * sc.base.omega_max
            end = integrate_unicycle(start, vc, wc, sim.dt)
            if env.grasp_is_robust(base_pose=end) and not _path_collides(env, vc, wc, np.zeros(6)):
                ok.append((_left_after_servo(env, end), end))
    assert len(ok) >= 2, "the scene must offer a choice of robust poses within one step"
    assert not env.grasp_is_robust(base_pose=start)  # "stop" reaches none
    best = min(ok, key=lambda x: x[0])[1]
    _, _, term, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
    assert info["base_lookahead"] and not term
    np.testing.assert_allclose(sim.base_pose, best, atol=1e-12)
    _, _, term, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
    assert term and info["grasp_eager"] and info["success"]
    # Far from the table no command is changed.
    env = _servo_env((-3.5, 0.0, 0.0), 1.0, lookahead=True)
    _, _, _, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
    assert not info["base_lookahead"]
    np.testing.assert_allclose(env.scene.base_pose, (-3.5, 0.0, 0.0), atol=1e-12)


def test_base_lookahead_keeps_pi_bases_command_when_it_is_best():
    """pi_base's own command is kept when no grid command leaves less grasp time (ties
    included): driving on at the command the lookahead itself chose is not changed."""
    env = _servo_env((-1.3, 0.0, 0.0), 0.0, lookahead=True)
    probe = _servo_env((-1.3, 0.0, 0.0), 0.0, lookahead=True)
    choice = probe.lookahead_command(0.0, 0.0)
    assert choice is not None
    assert env.lookahead_command(*choice) is None
    _, _, _, _, info = env.step(
        _a(
            env,
            2 * choice[0] / env.scenario.base.v_max - 1,
            choice[1] / env.scenario.base.omega_max,
            grasp=-1.0,
        )
    )
    assert not info["base_lookahead"]
    np.testing.assert_allclose(
        env.scene.base_pose,
        integrate_unicycle((-1.3, 0.0, 0.0), *choice, env.scene.dt),
        atol=1e-12,
    )


def test_grasp_rules_need_the_check():
    with pytest.raises(ValueError, match="grasp_check"):
        PreGraspEnv(eager_grasp=True)
    with pytest.raises(ValueError, match="grasp_check"):
        PreGraspEnv(stall_grasp=True)
    with pytest.raises(ValueError, match="eager_grasp"):
        PreGraspEnv(grasp_check=True, final_servo=True)
    with pytest.raises(ValueError, match="final_servo"):
        PreGraspEnv(grasp_check=True, eager_grasp=True, base_lookahead=True)


def test_step_info_dict_is_dataclasses_asdict():
    import dataclasses as dc

    env = PreGraspEnv()
    env.reset(seed=3)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    assert info == dc.asdict(env.last_info)
    info["terms"]["approach"] = 1e9  # the returned containers are the caller's own
    info["categories"].append("x")
    assert env.last_info.terms["approach"] != 1e9 and "x" not in env.last_info.categories

"""``rl.layers.frozen``: the fast deterministic view of a policy equals SB3's own
``predict(obs, deterministic=True)`` for every kind of policy the project acts with."""

from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import SAC

from drake_mm.config import Scenario
from rl.envs import PreGraspEnv
from rl.hrl_cl import StageEnv
from rl.hybrid import HybridSAC
from rl.layers import BaseLayerEnv, frozen
from rl.policy_io import load_layer_policy

SHIPPED = Path(__file__).resolve().parents[1] / "results" / "policy"


def _sac():
    return SAC("MlpPolicy", BaseLayerEnv(PreGraspEnv(Scenario())), seed=1, device="cpu")


def _hybrid():
    env = StageEnv(PreGraspEnv(Scenario()), 3)
    kw = {"net_arch": [32, 32], "hybrid": True, "grasp_bias": -2.0}
    return HybridSAC("MlpPolicy", env, seed=2, device="cpu", policy_kwargs=kw)


def _shipped(layer: int):
    return load_layer_policy(SHIPPED / f"layer{layer}")


MODELS = {
    "sac": _sac,
    "hybrid-sac": _hybrid,
    "shipped-layer1": lambda: _shipped(1),
    "shipped-layer2": lambda: _shipped(2),
    "shipped-layer3": lambda: _shipped(3),
}


@pytest.mark.parametrize("kind", list(MODELS))
def test_frozen_equals_sb3_predict(kind):
    model = MODELS[kind]()
    policy = getattr(model, "policy", model)
    space = policy.observation_space
    rng = np.random.default_rng(0)
    obs = rng.uniform(space.low, space.high, (300, *space.shape)).astype(np.float32)
    pi = frozen(model)
    for i, o in enumerate(obs):
        if i == 150:  # a training step in between switches the policy back to training mode
            policy.set_training_mode(True)
        got = pi(o)
        expected, _ = model.predict(o, deterministic=True)
        assert got.dtype == np.float64 and got.shape == policy.action_space.shape
        np.testing.assert_array_equal(got, expected.astype(float))  # bit for bit


def _drive_to_table(env, layer_env, scene, max_steps=25):
    """Steps layer 1 with the shipped pi_base; yields (info, robust by an independent check)."""
    pi = frozen(_shipped(1))
    obs, _ = layer_env.reset(options={"scene": scene})
    for _ in range(max_steps):
        obs, _, term, trunc, info = layer_env.step(pi(obs))
        yield info, term, trunc
        if term or trunc:
            return


def _robust_by_hand(env: PreGraspEnv, sigmas: float) -> bool:
    """The robust-reach condition from the IK solver's full sets: the true object pose and its
    +-k sigma shifts along the base frame's x, y and yaw (sigma at the true distance)."""
    from drake_mm.se2 import compose, relative

    base = env.scene.base_pose
    rel = relative(base, env.scene.object_pose)
    d = float(np.hypot(rel[0], rel[1]))
    s_xy, s_yaw = env.scenario.noise.position_per_m * d, env.scenario.noise.yaw_per_m * d
    axes = ((0, s_xy), (1, s_xy), (2, s_yaw))
    poses = [rel] + [rel + g * sigmas * s * np.eye(3)[ax] for ax, s in axes for g in (-1, 1)]
    return all(env.solver.compute(base, compose(base, p)).count > 0 for p in poses)


def test_layer1_reach_ends_at_the_first_robust_pose_and_pays_ik_there_only():
    from drake_mm.scenes import sample_scenes

    sc = Scenario()
    env = PreGraspEnv(sc)
    reach = BaseLayerEnv(env, reach_sigmas=sc.execution.sigmas)
    ended = 0
    for scene in sample_scenes(sc.sampler, 3, 4242):
        for info, term, _ in _drive_to_table(env, reach, scene):
            robust = not info["collided"] and _robust_by_hand(env, sc.execution.sigmas)
            assert info["reached"] == robust
            assert term == (robust or info["collided"])
            ik_paid = info["terms"]["ik"]
            assert ik_paid == (sc.rewards.alpha3 * info["ik_count"] if robust else 0.0)
        ended += info["reached"]
    assert ended == 3  # the shipped pi_base reaches a robust pose in every one of them


def test_layer1_without_reach_is_the_papers_eq2():
    from drake_mm.scenes import sample_scenes

    sc = Scenario()
    env = PreGraspEnv(sc)
    paper = BaseLayerEnv(env)
    scene = sample_scenes(sc.sampler, 1, 4242)[0]
    for info, _, _ in _drive_to_table(env, paper, scene):
        assert "reached" not in info
        assert info["terms"]["ik"] == sc.rewards.alpha3 * info["ik_count"]


def _hold_episode(env, layer_env, scene, stop_after_reach: bool):
    """Layer 1 with the shipped pi_base up to the reach, then pi_base's own commands or a
    standstill (v = 0, omega = 0: the action (-1, 0)). Returns the steps from the reach on as
    (info, reward, terminated, truncated), and the step at which the base first stood robust
    by an independent check (None: never)."""
    pi = frozen(_shipped(1))
    obs, _ = layer_env.reset(options={"scene": scene})
    sigmas = env.scenario.execution.sigmas
    after, reached_at = [], None
    for k in range(env.horizon):
        standstill = stop_after_reach and reached_at is not None
        action = np.array([-1.0, 0.0]) if standstill else pi(obs)
        obs, r, term, trunc, info = layer_env.step(action)
        if reached_at is None and not info["collided"] and _robust_by_hand(env, sigmas):
            reached_at = k
        if reached_at is not None:
            after.append((info, r, term, trunc))
        if term or trunc:
            break
    return after, reached_at


@pytest.mark.parametrize("stop_after_reach", [False, True])
def test_layer1_hold_goes_on_k_steps_past_the_reach_and_pays_a_collision_there(stop_after_reach):
    """With ``hold = K`` the episode does not end at the first robust pose (found here by the
    IK solver's own sets): it goes on up to K steps, |IK| paid at the reach only; a collision
    in them ends it with eq. (2)'s alpha2 and fails layer 1's validation, a base that stands
    still ends it after exactly K steps, each paying the time penalty alone. (The shipped
    pi_base drives on at full speed past the reach and touches the table within 3 steps in 100
    of 100 scenes of seed 777: the lever's point.)"""
    from drake_mm.scenes import sample_scenes
    from rl.learn.validation import evaluate_layer

    sc = Scenario()
    hold = 3
    env = PreGraspEnv(sc)
    layer = BaseLayerEnv(env, reach_sigmas=sc.execution.sigmas, hold=hold)
    rw = sc.rewards
    scenes = sample_scenes(sc.sampler, 3, 4242)
    failed = []
    for scene in scenes:
        after, reached_at = _hold_episode(env, layer, scene, stop_after_reach)
        assert reached_at is not None  # the shipped pi_base reaches a robust pose in each
        (first, _, term, _), rest = after[0], after[1:]
        assert first["reached"] and not term  # the reach does not end it
        assert first["terms"]["ik"] == rw.alpha3 * first["ik_count"] > 0
        assert 1 <= len(rest) <= hold
        for i, (info, r, term, trunc) in enumerate(rest):
            assert not info["reached"] and info["terms"]["ik"] == 0.0
            assert info["collided_after_reach"] == info["collided"]
            assert term == (info["collided"] or i == hold - 1) and not trunc
            expected = rw.alpha2 if info["collided"] else 0.0
            assert info["terms"]["collision"] == expected
            assert r == pytest.approx(rw.scale * sum(info["terms"][t] for t in BaseLayerEnv.terms))
        last = rest[-1][0]
        if stop_after_reach:  # standing still past a robust pose: nothing to touch
            assert len(rest) == hold and not last["collided"]
        failed.append(last["collided"])
    pi = frozen(_shipped(1))
    ok = evaluate_layer(layer, pi, scenes, layer=1)["success"]
    if not stop_after_reach:
        assert ok == pytest.approx(1.0 - np.mean(failed))
    with pytest.raises(ValueError, match="hold needs reach_sigmas"):
        BaseLayerEnv(env, hold=2)
    with pytest.raises(ValueError, match="whole number of steps"):
        BaseLayerEnv(env, reach_sigmas=2.0, hold=-1)


def test_layer2_robust_wait_charges_every_step_driven_on_from_a_robust_pose():
    from drake_mm.scenes import sample_scenes
    from rl.layers import GraspLayerEnv

    sc = Scenario()
    env = PreGraspEnv(sc)
    k = sc.execution.sigmas
    layer = GraspLayerEnv(env, frozen(_shipped(1)), wait_penalty=True, wait_sigmas=k)
    charged = 0
    for scene in sample_scenes(sc.sampler, 2, 4242):
        layer.reset(options={"scene": scene})
        for _ in range(sc.control.horizon):
            robust_before = _robust_by_hand(env, k)
            _, _, term, trunc, info = layer.step(np.array([-1.0]))  # never grasp
            assert info["terms"]["wait"] == (-sc.rewards.tau_time if robust_before else 0.0)
            charged += robust_before
            if term or trunc:
                break
    assert charged > 0  # the shipped pi_base drives through robust poses in these scenes


def test_layer2_grasp_success_pays_plus_or_minus_alpha4_by_the_true_ik_set():
    from drake_mm.scenes import sample_scenes
    from rl.layers import GraspLayerEnv

    sc = Scenario()
    env = PreGraspEnv(sc)
    layer = GraspLayerEnv(env, frozen(_shipped(1)), grasp_success=True)
    outcomes = set()
    for scene in sample_scenes(sc.sampler, 4, 4242):
        for steps_before_grasp in (3, 12):  # a grasp far from the table fails, near succeeds
            layer.reset(options={"scene": scene})
            for _ in range(steps_before_grasp):
                _, _, term, trunc, _ = layer.step(np.array([-1.0]))
                if term or trunc:
                    break
            else:
                n_true = env.solver.compute(env.scene.base_pose, env.scene.object_pose).count
                _, _, term, _, info = layer.step(np.array([1.0]))
                assert term and info["grasped"]
                want = sc.rewards.alpha4 if n_true > 0 else -sc.rewards.alpha4
                assert info["terms"]["grasp_ik"] == want
                outcomes.add(n_true > 0)
    assert outcomes == {True, False}


def test_layer3_pregrasp_targets_stand_back_along_the_approach_and_pay_eq6_there():
    """``pregrasp``: the targets of eqs. (6), (7) put the TCP (Drake FK) on a grasp frame moved
    back 5 cm along its approach axis, and an arm standing on one earns eq. (6)'s full alpha5
    at the grasp, where the paper's target (the grasp solutions) pays less."""
    from drake_mm.grasp_motion import PREGRASP_FRACTIONS
    from drake_mm.scenes import Scene
    from rl.layers import PREGRASP_TARGET, ArmLayerEnv

    sc = Scenario()
    env = PreGraspEnv(sc)
    st = env.station
    base, obj = np.array([-0.8, 0.0, -np.pi / 2]), np.array([0.0, 0.0, 0.3])
    targets = env.pregrasp_configurations(base, obj, PREGRASP_TARGET)
    assert len(targets) > 0
    back = sc.grasp_motion.pregrasp_offset * PREGRASP_FRACTIONS[PREGRASP_TARGET]
    plant = st.plant
    ctx = plant.CreateDefaultContext()
    for q_p in targets:
        plant.SetPositions(ctx, st.full_q(base, q_p, obj))
        X = [
            plant.CalcRelativeTransform(ctx, st.frames[f"grasp_{n}"], st.frames["tcp"])
            for n in st.grasp_names
        ]
        # On some grasp frame's approach axis (z), ``back`` behind it, with its orientation.
        assert (
            min(
                np.linalg.norm(x.translation() - [0.0, 0.0, -back])
                + np.linalg.norm(x.rotation().matrix() - np.eye(3))
                for x in X
            )
            < 1e-6
        )

    def always_grasp(obs):
        return np.array([1.0])

    def stand_still(obs):
        return np.array([-1.0, 0.0])

    paid = {}
    for pregrasp in (False, True):
        layer = ArmLayerEnv(env, stand_still, always_grasp, pregrasp=pregrasp)
        layer.reset(options={"scene": Scene(0, tuple(base), tuple(obj), 7)})
        env.scene.q_arm = targets[0].copy()  # the grasp step does not move the robot
        _, _, term, _, info = layer.step(np.zeros(6))
        assert term and info["grasped"]
        paid[pregrasp] = info["terms"]["arm_grasp"]
    assert paid[True] == sc.rewards.alpha5
    assert 0.0 < paid[False] < sc.rewards.alpha5


@pytest.mark.parametrize("penalty, charged", [(True, 1.0), (0.25, 0.25)])
def test_layer2_veto_penalty_charges_alpha4_for_each_vetoed_grasp_and_the_episode_goes_on(
    penalty, charged
):
    """Under the execution rules, pi_grasp's grasp where the check refuses it is vetoed (the
    robot drives on): with ``veto_penalty`` layer 2 pays -alpha4 for it (times a scale,
    ``train --layer2-veto-scale``, where one is given). At the start pose
    (2.5-3 m from the object, beyond the UR5e's reach) no IK set exists for any estimate, so
    the first grasp is vetoed whatever the check computes; without the rules it is carried out
    and the episode ends."""
    from drake_mm.scenes import sample_scenes
    from rl.layers import GraspLayerEnv
    from rl.registration import make_env

    sc = Scenario()
    alpha4, scale = sc.rewards.alpha4, sc.rewards.scale
    layer = GraspLayerEnv(
        make_env(sc, execution="ours"),
        frozen(_shipped(1)),
        grasp_success=True,
        veto_penalty=penalty,
    )
    assert "vetoed" in layer.terms
    vetoes = 0
    for scene in sample_scenes(sc.sampler, 2, 4242):
        layer.reset(options={"scene": scene})
        for step in range(sc.control.horizon):
            _, reward, term, trunc, info = layer.step(np.array([1.0]))  # grasp at every step
            assert info["grasp_vetoed"] or step > 0  # out of reach at the start
            # -charged * alpha4: a scale of 1 or 1/4 times 1e5 is exact in binary.
            assert info["terms"]["vetoed"] == (-charged * alpha4 if info["grasp_vetoed"] else 0.0)
            assert not (info["grasp_vetoed"] and term)  # a vetoed grasp drives on
            assert reward == pytest.approx(scale * sum(info["terms"][t] for t in layer.terms))
            vetoes += info["grasp_vetoed"]
            if term or trunc:
                assert info["grasped"]  # the first grasp the check accepts ends it
                break
    assert vetoes >= 2
    bare = GraspLayerEnv(PreGraspEnv(sc), frozen(_shipped(1)), veto_penalty=True)
    bare.reset(options={"scene": sample_scenes(sc.sampler, 1, 4242)[0]})
    _, _, term, _, info = bare.step(np.array([1.0]))
    assert term and info["grasped"] and info["terms"]["vetoed"] == 0.0  # nothing vetoes
    plain = GraspLayerEnv(make_env(sc, execution="ours"), frozen(_shipped(1)))
    assert "vetoed" not in plain.terms


def test_layer1_headroom_widens_the_action_space_and_the_environment_takes_it_clipped():
    """With ``headroom = h`` layer 1 acts in [-(1 + h), 1 + h]^2 and the environment takes the
    action clipped to [-1, 1]: on the same scenes and noise seeds, any action of the wide space
    gives exactly the observation, reward and ends that its clipped value gives the plain layer
    (independent reference: the plain layer, which clips nothing in [-1, 1]). The wide layer
    passes gymnasium's env checker; a headroom outside [0, MAX_HEADROOM] is refused."""
    from gymnasium.utils.env_checker import check_env

    from drake_mm.scenes import sample_scenes
    from rl.layers import MAX_HEADROOM

    sc, h = Scenario(), 0.15
    wide = BaseLayerEnv(PreGraspEnv(sc), reach_sigmas=sc.execution.sigmas, headroom=h)
    plain = BaseLayerEnv(PreGraspEnv(sc), reach_sigmas=sc.execution.sigmas)
    assert np.all(wide.action_space.high == np.float32(1 + h))
    assert np.all(wide.action_space.low == -np.float32(1 + h))
    rng = np.random.default_rng(11)
    past = 0
    for i, scene in enumerate(sample_scenes(sc.sampler, 2, 4242)):
        obs_w, _ = wide.reset(seed=i, options={"scene": scene})
        obs_p, _ = plain.reset(seed=i, options={"scene": scene})
        np.testing.assert_array_equal(obs_w, obs_p)
        for _ in range(8):
            a = rng.uniform(-(1 + h), 1 + h, 2)
            a[0] = max(a[0], 0.3)  # drive toward the table
            past += int(np.any(np.abs(a) > 1))
            out_w = wide.step(a)
            out_p = plain.step(np.clip(a, -1, 1))
            np.testing.assert_array_equal(out_w[0], out_p[0])
            assert out_w[1:4] == out_p[1:4]
            if out_w[2] or out_w[3]:
                break
    assert past  # some actions were past the environment's limits
    with pytest.warns(UserWarning, match="symmetric and normalized space"):  # SB3 rescales it
        check_env(BaseLayerEnv(PreGraspEnv(sc), headroom=h), skip_render_check=True)
    for bad in (-0.1, MAX_HEADROOM + 0.5, float("nan")):
        with pytest.raises(ValueError, match="headroom must be a number from 0 to 1"):
            BaseLayerEnv(PreGraspEnv(sc), headroom=bad)

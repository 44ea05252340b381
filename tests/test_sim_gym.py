"""drake_mm/PreGraspSim-v0 (rl/sim_gym.py): pydrake's DrakeGymEnv over the simulation Diagram,
against gymnasium's own checker, its own seeding contract, SB3 and the stepped environment."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

from drake_mm.scenes import Scene
from rl.sim_gym import SIM_ENV_ID, PreGraspSimEnv, register_sim_env

SCENE = Scene(0, (-2.4, -0.3, 0.1), (0.0, 0.0, 0.4), 11)


@pytest.fixture(scope="module")
def env():
    register_sim_env()
    e = gym.make(SIM_ENV_ID)
    yield e
    e.close()


def test_check_env_is_clean(env):
    from gymnasium.utils.env_checker import check_env

    assert isinstance(env.unwrapped, PreGraspSimEnv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught if "gymnasium" in str(w.filename)] == []


def _episode(env, seed: int, actions) -> list:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated, info["terms"]))
        if terminated or truncated:
            break
    return out


def test_reset_with_a_seed_reproduces_the_episode(env):
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (6, env.action_space.shape[0])).astype(np.float32)
    actions[:, 2:] = 0.0  # the arm held
    actions[:, -1] = -1.0  # no grasp: six steps of driving
    a, b = _episode(env, 17, actions), _episode(env, 17, actions)
    c = _episode(env, 18, actions)
    assert len(a) == len(b) == 7
    assert np.array_equal(a[0], b[0]) and not np.array_equal(a[0], c[0])
    for x, y in zip(a[1:], b[1:]):
        assert np.array_equal(x[0], y[0]) and x[1:4] == y[1:4] and x[4] == y[4]


def test_a_step_is_a_control_step_and_a_grasp_ends_the_episode(env):
    sim_env = env.unwrapped
    obs, info = sim_env.reset(options={"scene": SCENE})
    assert info["scene"] == SCENE and obs.dtype == np.float32
    drive = np.r_[1.0, 0.0, np.zeros(6), -1.0].astype(np.float32)  # v_max straight on
    _, reward, terminated, truncated, info = sim_env.step(drive)
    assert reward == pytest.approx(sim_env.rw.scale * sum(info["terms"].values()))
    dt = sim_env.scenario.control.dt
    assert info["time"] == pytest.approx(dt + 0.5 * sim_env.scenario.sim.time_step)
    assert not (terminated or truncated) and info["terms"]["time"] == -sim_env.rw.tau_time
    # The approach term is alpha1 x the distance gained (v_max dt less the ramp's loss).
    gained = info["terms"]["approach"] / sim_env.rw.alpha1
    v, a = sim_env.scenario.base.v_max, sim_env.scenario.base.accel_max
    assert gained == pytest.approx(v * dt - v * v / (2 * a), abs=0.02)
    grasp = drive.copy()
    grasp[0], grasp[-1] = -1.0, 1.0
    *_, terminated, truncated, info = sim_env.step(grasp)
    assert terminated and not truncated and info["failure"]  # far away: no IK
    with pytest.raises(ValueError, match="unknown reset options"):
        sim_env.reset(options={"bogus": 1})


def test_sac_trains_on_it(env):
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", env, learning_starts=8, batch_size=8, buffer_size=64, seed=0)
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(total_timesteps=16)
    assert model.num_timesteps == 16 and model.replay_buffer.size() == 16
    after = list(model.actor.parameters())
    assert any(not np.allclose(x.numpy(), y.detach().numpy()) for x, y in zip(before, after))
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


def test_a_stepped_policy_runs_in_it_as_in_the_example():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "examples" / "06_stepped_policy_in_drake_gym.py"
    spec = importlib.util.spec_from_file_location("example06", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.main(episodes=2, seed=0)
    assert set(out) == {"stepped", "simulator"}
    for rows in out.values():
        assert len(rows) == 2
        for r in rows:
            assert isinstance(r["success"], bool)
            assert r["nav"] is None or r["nav"] > 0


def test_layer1_on_the_simulator_is_eq2_of_the_simulated_motion():
    """BaseLayerSimEnv: gymnasium's checker is clean; a step's reward is eq. (2) computed by
    hand from the simulated base poses and the true IK set there; SB3's SAC trains on it."""
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3 import SAC

    from drake_mm.config import load_scenario
    from drake_mm.ik_set import IkSetSolver
    from rl.sim_gym import BaseLayerSimEnv

    sc = load_scenario()
    layer = BaseLayerSimEnv(PreGraspSimEnv(sc, noise_scale=0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(layer, skip_render_check=True)
    sim_env = layer.env
    solver = IkSetSolver(sim_env.twin.station)
    obs, _ = layer.reset(options={"scene": SCENE})
    assert obs.shape == (4,)
    rw = sc.rewards
    for _ in range(3):
        base0, _, obj = sim_env._poses()
        _, reward, term, trunc, _ = layer.step(np.array([1.0, 0.0]))  # full speed ahead
        base1, _, _ = sim_env._poses()
        n_ik = solver.compute(base1, obj, reasons=False).count
        d0, d1 = (float(np.hypot(*(b[:2] - obj[:2]))) for b in (base0, base1))
        expected = rw.alpha1 * (d0 - d1) + rw.alpha3 * n_ik - rw.tau_time
        assert reward == pytest.approx(rw.scale * expected, rel=1e-9, abs=1e-9)
        assert d0 - d1 > 0.1  # driving toward the object at close to 0.1 m/s for 1.5 s
        assert not (term or trunc)
    model = SAC("MlpPolicy", layer, learning_starts=4, batch_size=4, buffer_size=32, seed=0)
    model.learn(total_timesteps=8)
    assert model.num_timesteps == 8

"""HRL's hybrid-action SAC and CL's boosted stages (rl/hybrid.py, rl/baselines.py)."""

import json

import numpy as np
import pytest
import torch as th

from drake_mm.config import Scenario
from rl.envs import PreGraspEnv
from rl.hrl_cl import StageEnv, stage_budgets
from rl.hybrid import HybridSAC, PriorQ, grasp_logit_bias
from rl.learn.config import TrainConfig
from rl.learn.hrl_cl import train_hrl_cl
from rl.policy_io import params_hash


def _model(stage: int = 3, **kwargs) -> HybridSAC:
    env = StageEnv(PreGraspEnv(Scenario()), stage)
    return HybridSAC(
        "MlpPolicy",
        env,
        learning_starts=64,
        batch_size=32,
        seed=3,
        device="cpu",
        policy_kwargs={"net_arch": [32, 32], "hybrid": stage > 1, "grasp_bias": -2.0},
        **kwargs,
    )


def test_env_passes_gymnasium_and_sb3_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    for stage in (1, 2, 3):
        env = StageEnv(PreGraspEnv(Scenario()), stage)
        check_env(env, skip_render_check=True)
        sb3_check(env, warn=True)
    with pytest.raises(ValueError, match="stage 2 action must be 3 finite numbers"):
        env = StageEnv(PreGraspEnv(Scenario()), 2)
        env.reset(seed=0)
        env.step([0.0, float("nan"), 1.0])


def test_stage_actions_hold_what_is_not_introduced_yet():
    env = StageEnv(PreGraspEnv(Scenario()), 1)
    np.testing.assert_array_equal(env.full_action([0.5, -0.5]), [0.5, -0.5, 0, 0, 0, 0, 0, 0, -1])
    env = StageEnv(PreGraspEnv(Scenario()), 2)
    np.testing.assert_array_equal(env.full_action([0.5, -0.5, 1]), [0.5, -0.5, 0, 0, 0, 0, 0, 0, 1])
    assert env.terms[-2:] == ("grasp_ik", "no_grasp") and "arm_shaped" not in env.terms


def test_log_probabilities_are_the_squashed_gaussian_and_categorical_ones():
    """Against torch.distributions: log pi_c of a tanh-squashed Normal, and the discrete
    head's samples distributed as its probabilities (law of total expectation)."""
    model = _model()
    actor = model.actor
    obs = th.as_tensor(np.tile(model.observation_space.sample(), (20000, 1)))
    th.manual_seed(0)
    with th.no_grad():
        c, logp_c, _ = actor.sample(obs)
        mean, log_std, _ = actor.get_action_dist_params(obs)
        u = th.atanh(c.clamp(-1 + 1e-6, 1 - 1e-6))
        ref = th.distributions.Normal(mean, log_std.exp()).log_prob(u).sum(1)
        ref = ref - th.log(1 - c.pow(2) + 1e-6).sum(1)
        inside = c.abs().max(1)[0] < 0.99  # float32 atanh is inexact at saturation
        assert inside.sum() > 1000
        np.testing.assert_allclose(logp_c[inside].numpy(), ref[inside].numpy(), atol=2e-3)
        action, logp = actor.action_log_prob(obs)
    k = (action[:, -1] > 0).long()
    assert set(action[:, -1].unique().tolist()) <= {-1.0, 1.0}
    # The returned log-probability is log pi_c + log pi_d(k) of the action returned.
    with th.no_grad():
        lp_d = actor.grasp_log_probs(obs, action[:, :-1])
        mean2, log_std2, _ = actor.get_action_dist_params(obs)
        lp_c = actor.action_dist.proba_distribution(mean2, log_std2).log_prob(action[:, :-1])
    inside = action[:, :-1].abs().max(1)[0] < 0.99
    total = lp_c + lp_d.gather(1, k[:, None]).squeeze(1)
    np.testing.assert_allclose(logp[inside].numpy(), total[inside].numpy(), atol=1e-3)
    freq = k.float().mean().item()
    expected = lp_d[:, 1].exp().mean().item()
    assert abs(freq - expected) < 4 * np.sqrt(expected * (1 - expected) / len(k)) + 1e-3


def test_grasp_bias_gives_layer_twos_initial_grasp_probability():
    from math import atanh, erf, exp, sqrt

    b = grasp_logit_bias(-1.5, 0.8)
    p_layer2 = 0.5 * (1 - erf((atanh(0.6) + 1.5) / sqrt(2)))  # P(N(-1.5, 1) > atanh(0.6))
    assert 1 / (1 + exp(-b)) == pytest.approx(p_layer2, rel=1e-9)


def test_gradients_reach_both_heads_and_the_critic():
    model = _model()
    model.learn(64)  # fills the buffer, no update yet (learning_starts = 64)
    actor = model.actor
    before = {n: p.detach().clone() for n, p in actor.named_parameters()}
    critic_before = params_hash(model.critic)
    model.train(gradient_steps=1, batch_size=32)
    changed = {n for n, p in actor.named_parameters() if not th.equal(p, before[n])}
    assert any(n.startswith("mu.") for n in changed), changed
    assert any(n.startswith("grasp_head.") for n in changed), changed
    assert any(n.startswith("latent_pi.") for n in changed), changed
    assert params_hash(model.critic) != critic_before


def test_prior_stays_frozen_and_steers_the_new_actor():
    from rl.learn.hrl_cl import to_prior

    prior_model = _model(stage=2)
    prior_model.learn(64)
    frozen_hash = params_hash(prior_model)
    boosted = _model(stage=3)
    boosted.prior = PriorQ(prior_model, to_prior(3))
    assert all(not p.requires_grad for p in prior_model.critic.parameters())
    boosted.learn(200)  # 136 gradient steps through the prior
    assert params_hash(prior_model) == frozen_hash
    # The boosted Q is the prior's plus the residual.
    obs = th.as_tensor(np.stack([boosted.observation_space.sample() for _ in range(5)]))
    act = th.as_tensor(np.stack([boosted.action_space.sample() for _ in range(5)]))
    with th.no_grad():
        q = boosted._q(boosted.critic, obs, act)
        rho = th.min(th.cat(boosted.critic(obs, act), 1), 1, keepdim=True)[0]
        a2 = th.cat([act[:, :2], act[:, -1:]], 1)
        prior_q = th.min(th.cat(prior_model.critic(obs, a2), 1), 1, keepdim=True)[0]
    np.testing.assert_allclose(q.numpy(), (rho + prior_q).numpy(), rtol=1e-6, atol=1e-6)


def _tiny(method: str, seed: int = 0) -> TrainConfig:
    return TrainConfig(
        steps_per_layer=[150, 120, 90],
        learning_starts=50,
        batch_size=32,
        eval_every=60,
        eval_episodes=3,
        checkpoint_every=60,
        net_arch=[32, 32],
        seed=seed,
        method=method,
    )


def test_cl_stages_change_at_the_configured_steps_and_keep_earlier_stages_frozen(tmp_path):
    cfg = _tiny("cl")
    manifest = train_hrl_cl("cl", tmp_path, Scenario(), cfg, progress=False)
    res = manifest["results"]
    assert [res[s]["steps"] for s in ("stage1", "stage2", "stage3")] == [150, 120, 90]
    rows = list(__import__("csv").DictReader(open(tmp_path / "curve.csv")))
    starts = {}
    for r in rows:
        starts.setdefault(r["stage"], int(r["global_steps"]))
    assert starts == {"stage1": 0, "stage2": 150, "stage3": 270}
    assert int(rows[-1]["global_steps"]) == sum(cfg.steps_per_layer)
    # Each boosted stage recorded its prior's hash; it equals the prior's final hash.
    from rl.learn.hrl_cl import load_stage_model

    models: dict = {}
    for name in ("stage1", "stage2"):
        models[name] = load_stage_model(tmp_path, "cl", name, models)
    assert res["stage2"]["frozen_layer_hashes"] == {"stage1": params_hash(models["stage1"])}
    assert res["stage3"]["frozen_layer_hashes"] == {"stage2": params_hash(models["stage2"])}
    assert json.loads((tmp_path / "train.json").read_text())["config"]["method"] == "cl"
    assert (tmp_path / "curves.png").stat().st_size > 10_000


def test_hrl_gets_all_layers_steps_and_its_policy_file_acts_like_the_model(tmp_path, capsys):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rl.hrl_cl import SinglePolicy

    cfg = _tiny("hrl")
    assert stage_budgets("hrl", cfg.steps_per_layer) == [360]
    manifest = train_hrl_cl("hrl", tmp_path, Scenario(), cfg, progress=False)
    assert manifest["results"]["hrl"]["steps"] == 360
    # A plain line per validation (what a log file shows), the last one with the ETA fields.
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "validation success" in ln]
    assert [ln.split(",")[0] for ln in lines] == [f"hrl: step {k}/360" for k in range(0, 361, 60)]
    assert "steps/s, ETA" in lines[-1] and "pipeline" in lines[-1]
    # Every validation reaches TensorBoard, the last one included.
    (run,) = (tmp_path / "tb").iterdir()
    events = EventAccumulator(str(run))
    events.Reload()
    assert [e.step for e in events.Scalars("eval/success")][-1] == 360
    model = HybridSAC.load(tmp_path / "hrl" / "model.zip", device="cpu")
    policy = SinglePolicy(tmp_path, "hrl")  # policy.pt + policy.json, no pickle
    obs = np.stack([model.observation_space.sample() for _ in range(50)])
    ref = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(np.stack([policy.act(o) for o in obs]), ref, atol=1e-6)
    assert set(np.unique(ref[:, -1])) <= {-1.0, 1.0}


def test_resume_of_an_interrupted_hrl_run_finishes_it(tmp_path):
    import shutil

    cfg = _tiny("hrl")
    train_hrl_cl("hrl", tmp_path, Scenario(), cfg, progress=False)
    # As if stopped after the checkpoint at step 240: that checkpoint is the newest, the
    # layer is not done.
    (tmp_path / "hrl" / "done.json").unlink()
    ck = tmp_path / "hrl" / "checkpoints"
    for f in ck.iterdir():
        if "_360_" in f.name or "_300_" in f.name:
            f.unlink()
    shutil.rmtree(tmp_path / "tb")
    manifest = train_hrl_cl("hrl", tmp_path, Scenario(), cfg, resume=True, progress=False)
    rec = manifest["results"]["hrl"]
    assert rec["steps"] == 360
    assert rec["env_steps_per_s"] is not None  # it trained the remaining 120 steps


@pytest.mark.slow
def test_a_short_hrl_run_improves_over_the_untrained_policy_on_fixed_scenes(tmp_path):
    """6000 steps of HRL raise the validation return on the fixed validation scenes above the
    untrained policy's (the dense approach term of eq. (2) is learnable; the paper's claim is
    about success, which stays 0)."""
    cfg = TrainConfig(
        steps_per_layer=[2000, 2000, 2000],
        learning_starts=500,
        batch_size=64,
        eval_every=6000,
        eval_episodes=10,
        checkpoint_every=6000,
        select_best=False,
        seed=1,
        method="hrl",
    )
    train_hrl_cl("hrl", tmp_path, Scenario(), cfg, progress=False)
    with open(tmp_path / "hrl" / "curve.csv") as f:
        rows = list(__import__("csv").DictReader(f))
    assert [int(r["steps"]) for r in rows] == [0, 6000]
    assert float(rows[-1]["return"]) > float(rows[0]["return"]) + 5.0


def test_export_policy_converts_a_baselines_last_model(tmp_path):
    from drake_mm.cli import main
    from rl.hrl_cl import SinglePolicy

    train_hrl_cl("hrl", tmp_path, Scenario(), _tiny("hrl"), progress=False)
    for f in (tmp_path / "hrl").glob("policy.*"):
        f.unlink()
    assert main(["export-policy", str(tmp_path), "--method", "hrl", "--model", "final"]) == 0
    final = HybridSAC.load(tmp_path / "hrl" / "final.zip", device="cpu")
    obs = np.stack([final.observation_space.sample() for _ in range(20)])
    policy = SinglePolicy(tmp_path, "hrl")
    np.testing.assert_allclose(
        np.stack([policy.act(o) for o in obs]), final.predict(obs, deterministic=True)[0], atol=1e-6
    )
    assert main(["export-policy", str(tmp_path), "--method", "cl"]) == 2  # no stage folders

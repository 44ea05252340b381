"""Hybrid-action SAC (HyRL) and its boosted form (BHyRL) as a small extension of SB3's SAC.

The robot's full action is continuous (a_base, a_arm) plus one discrete choice (a_grasp). The
reference for hybrid RL the paper uses (HyRL; Jauhri, Peters, Chalvatzaki 2022, after
Delalleau et al. 2019) factorises the policy as

    pi(c, k | s) = pi_c(c | s) * pi_d(k | s, c)

* ``pi_c``: SB3's tanh-squashed Gaussian over the continuous dimensions (:class:`HybridActor`
  is SB3's ``Actor`` for them);
* ``pi_d``: a categorical grasp head over k in {no grasp, grasp}, an MLP on the state features
  *and the continuous action*;
* the entropy term of SAC is the sum of both log-probabilities, log pi_c + log pi_d, with one
  temperature (SB3's automatic tuning, target -dim(action));
* one critic Q(s, c, k) over the full action: the environment's Box action, whose last entry is
  the grasp as -1 / +1 (the environment grasps when (a + 1) / 2 > tau_grasp, so +1 always
  grasps and -1 never does); the replay buffer stores exactly what the environment received.

With two discrete values the expectations over k are exact sums: the soft value of the next
state is E_c[sum_k pi_d(k) (min Q'(s', c, k) - alpha (log pi_c + log pi_d(k)))], the actor
loss E_c[sum_k pi_d(k) (alpha (log pi_c + log pi_d(k)) - min Q(s, c, k))], so gradients reach
the continuous head through the reparameterised c (and through pi_d's input) and the discrete
head through its probabilities.

**Boosting** (BHyRL, used by the CL baseline): a frozen prior critic Q_prior of an earlier task
is added to this one, Q(s, a) = Q_prior(s, a_prior) + rho(s, a), and only the residual rho is
learned (``HybridSAC(prior=...)``): the actor is steered by the prior from its first update.
The prior's parameters never change (they are not in any optimiser and require no gradient);
gradients flow through it to the action only.

``hybrid=False`` (no discrete head) is plain SAC with the same machinery (used for stages
without a grasp action).
"""

from collections.abc import Callable

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn
from torch.nn import functional as F  # noqa: N812 (torch's convention)

GRASP_VALUES = (-1.0, 1.0)  # the last action entry for k = 0 (no grasp), 1 (grasp)


def grasp_logit_bias(score_bias: float, tau_grasp: float) -> float:
    """The grasp head's initial logit of "grasp" that gives the probability with which the
    layered ``ours``' layer 2 starts grasping (score mean tanh(``score_bias``), unit std in
    pre-tanh space, grasp when (score + 1) / 2 > tau_grasp): the same grasp-averse start."""
    from math import atanh, erf, log, sqrt

    threshold = atanh(2.0 * tau_grasp - 1.0)
    p = 0.5 * (1.0 - erf((threshold - score_bias) / sqrt(2.0)))
    p = min(max(p, 1e-6), 1 - 1e-6)
    return log(p / (1.0 - p))


class HybridActor(Actor):
    """SB3's squashed-Gaussian actor over the continuous dimensions plus a categorical grasp
    head on (state features, continuous action)."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        *,
        hybrid: bool = True,
        grasp_bias: float = 0.0,
        **kwargs,
    ):
        self.hybrid = hybrid
        continuous = action_space
        if hybrid:
            continuous = spaces.Box(action_space.low[:-1], action_space.high[:-1], dtype=np.float32)
        super().__init__(
            observation_space,
            continuous,
            net_arch,
            features_extractor,
            features_dim,
            activation_fn=activation_fn,
            **kwargs,
        )
        if hybrid:
            d_c = int(np.prod(continuous.shape))
            layers = create_mlp(features_dim + d_c, 2, net_arch, activation_fn)
            self.grasp_head = nn.Sequential(*layers)
            last = self.grasp_head[-1]
            assert isinstance(last, nn.Linear)
            with th.no_grad():
                last.bias.copy_(th.tensor([0.0, float(grasp_bias)]))

    def grasp_log_probs(self, obs: PyTorchObs, c: th.Tensor) -> th.Tensor:
        """log pi_d(k | s, c) for k = 0, 1: shape (B, 2)."""
        features = self.extract_features(obs, self.features_extractor)
        return th.log_softmax(self.grasp_head(th.cat([features, c], dim=1)), dim=1)

    def sample(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        """(c, log pi_c(c | s) (B,), log pi_d(. | s, c) (B, 2) or None), c reparameterised."""
        mean, log_std, kwargs = self.get_action_dist_params(obs)
        c, logp_c = self.action_dist.log_prob_from_params(mean, log_std, **kwargs)
        if not self.hybrid:
            return c, logp_c, None
        return c, logp_c, self.grasp_log_probs(obs, c)

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        mean, log_std, kwargs = self.get_action_dist_params(obs)
        c = self.action_dist.actions_from_params(
            mean, log_std, deterministic=deterministic, **kwargs
        )
        if not self.hybrid:
            return c
        logp = self.grasp_log_probs(obs, c)
        if deterministic:
            k = logp.argmax(dim=1)
        else:
            k = th.distributions.Categorical(logits=logp).sample()
        return th.cat([c, (2.0 * k - 1.0).unsqueeze(1).to(c.dtype)], dim=1)

    def action_log_prob(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """A sampled full action and log pi_c + log pi_d of it (SB3's interface)."""
        c, logp_c, logp_d = self.sample(obs)
        if logp_d is None:
            return c, logp_c
        k = th.distributions.Categorical(logits=logp_d).sample()
        action = th.cat([c, (2.0 * k - 1.0).unsqueeze(1).to(c.dtype)], dim=1)
        return action, logp_c + logp_d.gather(1, k.unsqueeze(1)).squeeze(1)


class HybridSACPolicy(SACPolicy):
    """SB3's SACPolicy with a :class:`HybridActor` (critics unchanged: over the full action)."""

    def __init__(self, *args, hybrid: bool = True, grasp_bias: float = 0.0, **kwargs):
        self.hybrid = hybrid
        self.grasp_bias = grasp_bias
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor=None) -> HybridActor:
        kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return HybridActor(hybrid=self.hybrid, grasp_bias=self.grasp_bias, **kwargs).to(self.device)

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data.update(hybrid=self.hybrid, grasp_bias=self.grasp_bias)
        return data


Prior = Callable[[th.Tensor, th.Tensor], th.Tensor]


class PriorQ:
    """A frozen earlier task's Q as a prior: ``min_i Q_i(s, to_prior(a))`` (plus that task's
    own prior), its parameters never trained.

    Args:
        model: The earlier task's :class:`HybridSAC` (its critic, and prior if boosted).
        to_prior: Maps this task's action batch (B, d) to the earlier task's (B, d').
    """

    def __init__(self, model: "HybridSAC", to_prior: Callable[[th.Tensor], th.Tensor]):
        self.critic = model.critic
        self.prior: Prior | None = model.prior
        self.to_prior = to_prior
        for p in self.critic.parameters():
            p.requires_grad_(False)
        self.critic.set_training_mode(False)

    def __call__(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        a = self.to_prior(actions)
        q = th.min(th.cat(self.critic(obs, a), dim=1), dim=1, keepdim=True)[0]
        if self.prior is not None:
            q = q + self.prior(obs, a)
        return q


class HybridSAC(SAC):
    """SAC over a hybrid action (:class:`HybridSACPolicy`), optionally boosted by a frozen
    ``prior`` Q (see the module docstring). ``policy_kwargs`` take ``hybrid`` and
    ``grasp_bias`` besides SAC's."""

    policy_aliases = {"MlpPolicy": HybridSACPolicy}  # noqa: RUF012 (SB3's convention)

    def __init__(self, policy, env, *args, prior: Prior | None = None, **kwargs):
        self.prior = prior
        super().__init__(policy, env, *args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        # The prior is rebuilt from its own files (it belongs to another task's model).
        return [*super()._excluded_save_params(), "prior"]

    def _q(self, critic, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """min over the twin critics (+ the prior): (B, 1)."""
        q = th.min(th.cat(critic(obs, actions), dim=1), dim=1, keepdim=True)[0]
        return q if self.prior is None else q + self.prior(obs, actions)

    def _with_grasp(self, c: th.Tensor, k: int) -> th.Tensor:
        return th.cat([c, th.full((len(c), 1), GRASP_VALUES[k], dtype=c.dtype)], dim=1)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)
        actor: HybridActor = self.actor  # type: ignore[assignment]
        ent_coef_losses, ent_coefs, actor_losses, critic_losses = [], [], [], []
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            obs = data.observations
            c, logp_c, logp_d = actor.sample(obs)
            if logp_d is None:
                expected_logp = logp_c.reshape(-1, 1)
            else:
                p_d = logp_d.exp()
                expected_logp = (logp_c + (p_d * logp_d).sum(dim=1)).reshape(-1, 1)

            # Temperature (SB3's automatic entropy tuning on the summed log-probability).
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                assert isinstance(self.target_entropy, float)
                ent_coef_loss = -(
                    self.log_ent_coef * (expected_logp + self.target_entropy).detach()
                ).mean()
                ent_coef_losses.append(ent_coef_loss.item())
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            ent_coefs.append(ent_coef.item())

            # Critic (the residual when boosted): soft Bellman target, exact over k.
            with th.no_grad():
                c2, logp_c2, logp_d2 = actor.sample(data.next_observations)
                if logp_d2 is None:
                    v_next = self._q(self.critic_target, data.next_observations, c2)
                    v_next = v_next - ent_coef * logp_c2.reshape(-1, 1)
                else:
                    p2 = logp_d2.exp()
                    v_next = th.zeros_like(logp_c2).reshape(-1, 1)
                    for k in (0, 1):
                        q = self._q(
                            self.critic_target, data.next_observations, self._with_grasp(c2, k)
                        )
                        lp = (logp_c2 + logp_d2[:, k]).reshape(-1, 1)
                        v_next = v_next + p2[:, k : k + 1] * (q - ent_coef * lp)
                target = data.rewards + (1 - data.dones) * discounts * v_next
            prior_q = 0.0 if self.prior is None else self.prior(obs, data.actions)
            current = [q + prior_q for q in self.critic(obs, data.actions)]
            critic_loss = 0.5 * sum(F.mse_loss(q, target) for q in current)
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            # Actor: both heads, through the critic's (and prior's) action input.
            if logp_d is None:
                q_pi = self._q(self.critic, obs, c)
                actor_loss = (ent_coef * logp_c.reshape(-1, 1) - q_pi).mean()
            else:
                per_k = []
                for k in (0, 1):
                    q_pi = self._q(self.critic, obs, self._with_grasp(c, k))
                    lp = (logp_c + logp_d[:, k]).reshape(-1, 1)
                    per_k.append(p_d[:, k : k + 1] * (ent_coef * lp - q_pi))
                actor_loss = (per_k[0] + per_k[1]).mean()
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if ent_coef_losses:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))


__all__ = [
    "GRASP_VALUES",
    "HybridActor",
    "HybridSAC",
    "HybridSACPolicy",
    "PriorQ",
    "grasp_logit_bias",
]

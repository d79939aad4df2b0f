"""SAC regularised towards a rule-based prior policy (SAC with a behaviour-cloning term).

In a ~10-minute budget plain SAC does not find night flushing or the economizer on its own (see
the control notes: 0-4 % saving). So, as in TD3+BC (Fujimoto & Gu 2021) and SAC from
demonstrations, the actor's loss gets a term that pulls its deterministic action towards the
prior's action for the same observation (`hvac/prior_policy.py`), and the Q term is normalised by
the batch's mean |Q| so the pull's weight means the same whatever the reward's scale:

    actor loss = (alpha log pi - Q(s, pi)) / mean|Q| + w * mean ||tanh(mu(s)) - a_prior(s)||^2

The warm-up (before `learning_starts`) collects the prior's actions plus Gaussian noise instead
of uniform random ones, so the critic first learns about behaviour worth improving on. The
agent stays a plain SB3 SAC policy: `SAC.load` reads it, the bundle exports its actor.

`train` is stable-baselines3 2.9.2's `SAC.train` (pinned) with that one term added.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

PriorFn = Callable[[np.ndarray], np.ndarray]  # (N, N_OBS) observations -> (N, 3) in [-1, 1]


class PriorSAC(SAC):
    def __init__(
        self,
        *args: Any,
        prior: PriorFn | None = None,
        prior_weight: float = 0.0,
        prior_noise: float = 0.3,
        **kwargs: Any,
    ) -> None:
        self.prior, self.prior_weight, self.prior_noise = prior, prior_weight, prior_noise
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "prior"]  # a closure over the site

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.prior is None or self.num_timesteps >= learning_starts:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        assert self._last_obs is not None
        a = self.prior(np.asarray(self._last_obs))
        a = a + self.prior_noise * np.random.standard_normal(a.shape)  # SB3 seeds numpy
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        return a, a

    def _prior_term(self, obs: th.Tensor, mean: th.Tensor) -> th.Tensor:
        """mean ||tanh(mu(s)) - a_prior(s)||^2 over the batch (mean: the actor's mu(obs))."""
        assert self.prior is not None
        target = th.as_tensor(self.prior(obs.cpu().numpy()), dtype=obs.dtype)
        return ((th.tanh(mean) - target) ** 2).sum(dim=1).mean()

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        use_prior = self.prior is not None and self.prior_weight > 0.0
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)
        ent_coef_losses, ent_coefs, actor_losses, critic_losses, prior_losses = [], [], [], [], []

        for gradient_step in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            if self.use_sde:
                self.actor.reset_noise()
            # Actor.action_log_prob, with the mean kept for the prior term (one actor pass)
            mean, log_std, kw = self.actor.get_action_dist_params(replay_data.observations)
            actions_pi, log_prob = self.actor.action_dist.log_prob_from_params(mean, log_std, **kw)
            log_prob = log_prob.reshape(-1, 1)

            ent_coef_loss = None
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                assert isinstance(self.target_entropy, float)
                ent_coef_loss = -(
                    self.log_ent_coef * (log_prob + self.target_entropy).detach()
                ).mean()
                ent_coef_losses.append(ent_coef_loss.item())
            else:
                ent_coef = self.ent_coef_tensor
            ent_coefs.append(ent_coef.item())
            if ent_coef_loss is not None and self.ent_coef_optimizer is not None:
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()

            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(
                    replay_data.next_observations
                )
                next_q = th.cat(self.critic_target(replay_data.next_observations, next_actions), 1)
                next_q, _ = th.min(next_q, dim=1, keepdim=True)
                next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target_q = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q

            current_q = self.critic(replay_data.observations, replay_data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            q_pi = th.cat(self.critic(replay_data.observations, actions_pi), dim=1)
            min_qf_pi, _ = th.min(q_pi, dim=1, keepdim=True)
            actor_loss = (ent_coef * log_prob - min_qf_pi).mean()
            if use_prior:
                prior_loss = self._prior_term(replay_data.observations, mean)
                prior_losses.append(prior_loss.item())
                scale = min_qf_pi.abs().mean().detach().clamp_min(1e-6)
                actor_loss = actor_loss / scale + self.prior_weight * prior_loss
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if ent_coef_losses:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))
        if prior_losses:
            self.logger.record("train/prior_loss", np.mean(prior_losses))

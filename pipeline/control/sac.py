"""Soft Actor-Critic (stable-baselines3) trained inside the learned zone model.

One dataclass of hyperparameters (paper Table A2 where it says), one function that builds the
environment and the agent, one that trains with progress. With N envs, SB3's `train_freq`
counts vector steps (N transitions each) and `gradient_steps` the updates per vector step.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from pipeline.control.envs import EnvSource, ZoneVecEnv
from pipeline.control.episodes import EPISODE_STEPS, measured_transitions
from pipeline.control.prior_sac import PriorFn, PriorSAC
from pipeline.control.replay import HybridReplayBuffer
from pipeline.hvac.prior_policy import prior_action


@dataclass(frozen=True)
class SacConfig:
    """Table A2 where it holds: 2 hidden layers, tau 0.05, gamma 0.98. Two settings differ, for
    the 10-minute demo budget on 2 cores, and are stated: lr 3e-4 (not 1e-4) and batch 1024 (not
    2048), which learned the same task in fewer updates in our runs (see the control notes)."""

    timesteps: int = 300_000
    """transitions to collect, all envs together"""
    num_envs: int = 64
    """zones stepped together (one batched model call per vector step)"""
    hidden: int = 128
    """width of each of the 2 hidden layers of actor and critics (Table A2 leaves it open;
    128 keeps a 2048 batch fast on 2 cores and is ample for 17 inputs)"""
    learning_rate: float = 3e-4
    batch_size: int = 1024
    tau: float = 0.05
    gamma: float = 0.98
    train_freq: int = 1
    """vector steps between updates"""
    gradient_steps: int = 4
    """updates after each train_freq vector steps"""
    learning_starts: int = 8_192
    """transitions collected with random actions before the first update"""
    buffer_size: int = 300_000
    measured_share: float = 0.1
    """share of every batch drawn from the train span's measured transitions (hybrid replay)"""
    ensemble: int = 3
    """PI-ModNNs (seeds); each episode's dynamics is one of them"""
    penalty_per_f: float = 0.05
    """lambda: reward cost per degF of the members' spread of the next temperature"""
    action_support: bool = False
    """hold actions inside the range of the logged actions"""
    margin_c: float = 0.3
    """train against the comfort bounds narrowed by this much on each side (degC), so the
    learned model's error does not carry the agent out of the real bounds"""
    ent_coef: str = "auto_0.01"
    """SAC's entropy coefficient, tuned from this start: the rewards are O(0.01-0.1) per step,
    so SB3's default start of 1.0 would drown them in the entropy bonus for most of training"""
    reward: str = "default"
    """reward preset: `default` (energy term balanced) or `paper` (Table A3 as printed)"""
    prior: str = "rules"
    """policy the actor is regularised towards (`control/prior_sac.py`): `rules` (economizer,
    night flushing, cooling near the upper bound: `hvac/prior_policy.py`) or `none` (plain SAC)"""
    prior_weight: float = 0.4
    """w of the actor's pull towards the prior (the Q term is normalised to O(1)); 0: none"""
    prior_noise: float = 0.3
    """std of the Gaussian noise on the prior's actions during the warm-up"""
    seed: int = 0
    threads: int = 2

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Progress(BaseCallback):
    """Calls `report(dict)` every `every` transitions and at the end: steps, reward, updates."""

    def __init__(self, report: Callable[[dict[str, Any]], None], every: int) -> None:
        super().__init__()
        self.report, self.every, self.next_at = report, every, every
        self.t0 = time.perf_counter()
        self.curve: list[dict[str, Any]] = []
        self._sum = np.zeros(1)
        self._n = 0

    def _on_step(self) -> bool:
        self._sum[0] += float(np.mean(self.locals["rewards"]))
        self._n += 1
        if self.num_timesteps >= self.next_at:
            self.next_at += self.every
            self._record()
        return True

    def _on_training_end(self) -> None:
        if self._n:  # the steps since the last report, so even a short run has a curve
            self._record()

    def _record(self) -> None:
        core = self.training_env.core  # type: ignore[attr-defined]
        mean = float(self._sum[0] / max(self._n, 1))
        row = {
            "timesteps": int(self.num_timesteps),
            "seconds": round(time.perf_counter() - self.t0, 1),
            "mean_step_reward": mean,
            "episode_reward": mean * EPISODE_STEPS,
            "updates": int(self.model._n_updates),
            "episode_starts": int(len(core.data.starts)),
        }
        self.curve.append(row)
        self.report(row)
        self._sum[:] = 0
        self._n = 0


def make_agent(source: EnvSource, cfg: SacConfig) -> tuple[PriorSAC, ZoneVecEnv]:
    env = ZoneVecEnv(source, cfg.num_envs, seed=cfg.seed)
    env.seed(cfg.seed)
    measured = measured_transitions(source.data, source.weights) if cfg.measured_share else None
    agent = PriorSAC(
        "MlpPolicy",
        env,
        learning_rate=cfg.learning_rate,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=cfg.train_freq,
        gradient_steps=cfg.gradient_steps,
        ent_coef=cfg.ent_coef,
        replay_buffer_class=HybridReplayBuffer,
        replay_buffer_kwargs={"measured": measured, "measured_share": cfg.measured_share},
        # foreach Adam: one fused update over the small tensors (the default on CPU is a loop)
        policy_kwargs={"net_arch": [cfg.hidden, cfg.hidden], "optimizer_kwargs": {"foreach": True}},
        seed=cfg.seed,
        device="cpu",
        verbose=0,
        prior=prior_fn(source, cfg.prior),
        prior_weight=cfg.prior_weight,
        prior_noise=cfg.prior_noise,
    )
    return agent, env


PRIORS = ("rules", "none")


def prior_fn(source: EnvSource, name: str) -> PriorFn | None:
    """The prior policy of the environment's site, by name."""
    if name == "none":
        return None
    if name != "rules":
        raise ValueError(f"unknown prior {name!r}; expected one of {PRIORS}")
    site = source.data.site

    def rules(obs: np.ndarray) -> np.ndarray:
        return prior_action(obs, site.comfort, site.actuators)

    return rules


def train_agent(
    source: EnvSource,
    cfg: SacConfig,
    report: Callable[[dict[str, Any]], None] = lambda row: None,
    every: int = 20_000,
) -> tuple[PriorSAC, list[dict[str, Any]]]:
    """Train SAC in the model; returns the agent and its learning curve."""
    prev = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        agent, _ = make_agent(source, cfg)
        progress = Progress(report, every)
        agent.learn(total_timesteps=cfg.timesteps, callback=progress)
    finally:
        torch.set_num_threads(prev)
    return agent, progress.curve

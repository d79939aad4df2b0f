"""Soft Actor-Critic (stable-baselines3) trained inside the learned zone model.

One dataclass of hyperparameters (paper Table A2 where it says), one function that builds the
environment and the agent, one that trains with progress. With N envs, SB3's `train_freq`
counts vector steps (N transitions each) and `gradient_steps` the updates per vector step.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from pipeline.control.envs import EnvSource, ZoneVecEnv
from pipeline.control.episodes import EPISODE_STEPS, as_residuals, measured_transitions
from pipeline.control.held_out import held_out_return
from pipeline.control.prior_sac import PriorFn, PriorSAC
from pipeline.control.replay import HybridReplayBuffer
from pipeline.control.teacher import choose_teacher
from pipeline.control.threads import torch_threads
from pipeline.hvac import agent_io
from pipeline.hvac.prior_policy import prior_action


@dataclass(frozen=True)
class SacConfig:
    """Table A2 where it holds: 2 hidden layers, tau 0.05, gamma 0.98. Two settings differ, for
    the 10-minute demo budget on 2 cores, and are stated: lr 3e-4 (not 1e-4) and batch 1024 (not
    2048), which learned the same task in fewer updates in our runs (see the control notes)."""

    timesteps: int = 120_000
    """transitions to collect, all envs together. The held-out return peaked near 50k in the
    300k runs of the earlier demo and fell after; the checkpoint that ships is the best on
    the held-out episodes (`eval_every`), so a longer run can only match it, at more cost"""
    eval_every: int = 10_000
    """transitions between evaluations of the deterministic policy on the held-out episodes
    (every validation-span start day on every ensemble member); the best one is kept"""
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
    margin_c: float = 0.0
    """train against the comfort bounds narrowed by this much on each side (degC), so the
    learned model's error does not carry the agent out of the real bounds. 0.3, then 0.1, before
    the agent ran on its teacher; chosen with the prior on the office's train and validation
    days (`benchmarks/choose_agent.py`: 16.2 % at 0.055 degC*h/day with 0, 15.3 % at 0.030 with
    0.1; the comfort guard and the comfort rule hold the real bounds)"""
    ent_coef: str = "auto_0.01"
    """SAC's entropy coefficient, tuned from this start: the rewards are O(0.01-0.1) per step,
    so SB3's default start of 1.0 would drown them in the entropy bonus for most of training"""
    reward: str = "default"
    """reward preset: `default` (energy term balanced) or `paper` (Table A3 as printed)"""
    prior: str = "teacher"
    """the rules the agent starts from and the actor is regularised towards
    (`control/prior_sac.py`; a residual agent runs on them): `teacher` (the hand rules with
    settings searched in the learned model on the held-out episodes: `control/teacher.py`),
    `rules` (the hand rules: economizer, night flushing, cooling near the upper bound:
    `hvac/prior_policy.py`) or `none` (plain SAC)"""
    prior_weight: float = 6.0
    """w of the actor's pull towards the prior (the Q term is normalised to O(1)); 0: none.
    With the residual (below) the pull is towards a residual of 0, the rules' own action.
    Chosen with `residual_scale` and `margin_c` on the virtual office's 37 train and validation
    days in closed loop on EnergyPlus, never the test days (`benchmarks/choose_agent.py`)"""
    prior_noise: float = 0.3
    """std of the Gaussian noise on the prior's actions during the warm-up"""
    residual_scale: float = 0.3
    """> 0: the actor's output is a residual on the rules, times this (`hvac/residual.py`); the
    prior then pulls the residual towards 0, i.e. the action towards the rules'. 0: the actor's
    output is the action itself (as before)"""
    seed: int = 0
    threads: int = 2
    """torch threads at most; fewer when other work keeps cores busy (`control/threads.py`);
    0: every core"""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Progress(BaseCallback):
    """Every `every` transitions and at the end: the training reward, the held-out return of
    the deterministic policy, the best checkpoint so far (its weights kept), and the time left
    at the rate so far; `report(row)` is called with each row."""

    def __init__(
        self,
        report: Callable[[dict[str, Any]], None],
        every: int,
        source: EnvSource | None = None,
        total: int = 0,
    ) -> None:
        super().__init__()
        self.report, self.every, self.next_at = report, every, every
        self.source, self.total = source, total
        self.t0 = time.perf_counter()
        self.curve: list[dict[str, Any]] = []
        self._sum = np.zeros(1)
        self._n = 0
        self.best: tuple[float, int, dict[str, Any]] | None = None  # (return, step, weights)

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

    def _held_out(self) -> float | None:
        if self.source is None or self.num_timesteps < getattr(self.model, "learning_starts", 0):
            return None
        model = self.model

        def policy(obs: np.ndarray) -> np.ndarray:
            return model.predict(obs, deterministic=True)[0]

        value = held_out_return(policy, self.source)
        if np.isfinite(value) and (self.best is None or value > self.best[0]):
            weights = copy.deepcopy(self.model.policy.state_dict())
            self.best = (value, int(self.num_timesteps), weights)
        return value

    def restore_best(self) -> dict[str, Any] | None:
        """Load the best checkpoint's weights into the agent; what was chosen, or None."""
        if self.best is None:
            return None
        value, step, weights = self.best
        self.model.policy.load_state_dict(weights)
        return {"timesteps": step, "held_out_return": value, "of": int(self.num_timesteps)}

    def _record(self) -> None:
        core = self.training_env.core  # type: ignore[attr-defined]
        mean = float(self._sum[0] / max(self._n, 1))
        seconds = time.perf_counter() - self.t0
        held_out = self._held_out()
        left = max(self.total - self.num_timesteps, 0)
        row = {
            "timesteps": int(self.num_timesteps),
            "seconds": round(seconds, 1),
            "eta_seconds": round(seconds / max(self.num_timesteps, 1) * left, 0),
            "mean_step_reward": mean,
            "episode_reward": mean * EPISODE_STEPS,
            "held_out_return": held_out,
            "best_timesteps": self.best[1] if self.best else None,
            "updates": int(self.model._n_updates),
            "episode_starts": int(len(core.data.starts)),
            "held_out_episodes": int(len(core.data.val_starts) * len(core.steppers)),
        }
        self.curve.append(row)
        self.report(row)
        self._sum[:] = 0
        self._n = 0


def make_agent(source: EnvSource, cfg: SacConfig) -> tuple[PriorSAC, ZoneVecEnv]:
    env = ZoneVecEnv(source, cfg.num_envs, seed=cfg.seed)
    env.seed(cfg.seed)
    measured = measured_transitions(source.data, source.weights) if cfg.measured_share else None
    if measured is not None and source.residual_scale > 0.0:
        measured = as_residuals(measured, source.data.site, source.residual_scale, source.rules)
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


PRIORS = ("teacher", "rules", "none")


def prior_fn(source: EnvSource, name: str) -> PriorFn | None:
    """The prior policy of the environment's site, by name, as the actor outputs it: the rules
    the source runs on (the teacher's settings once chosen: `train_agent`), for a residual
    agent as a residual of 0."""
    if name == "none":
        return None
    if name not in PRIORS:
        raise ValueError(f"unknown prior {name!r}; expected one of {PRIORS}")
    site = source.data.site

    def rules(obs: np.ndarray) -> np.ndarray:
        if source.residual_scale > 0.0:  # the rules' own action: no residual
            return np.zeros((np.asarray(obs).reshape(-1, agent_io.N_OBS).shape[0], 3))
        return prior_action(obs, site.comfort, site.actuators, source.rules)

    return rules


@dataclass(frozen=True)
class Training:
    """What `train_agent` returns beside the agent: its curve, the checkpoint that was kept
    (None: the last; no held-out episode), and the threads it ran on, with the rule's why."""

    curve: list[dict[str, Any]]
    checkpoint: dict[str, Any] | None
    threads: int
    threads_why: str
    teacher: dict[str, Any] | None = None  # Teacher.to_dict() for the `teacher` prior


def train_agent(
    source: EnvSource,
    cfg: SacConfig,
    report: Callable[[dict[str, Any]], None] = lambda row: None,
    every: int | None = None,
    trial: Any = None,
) -> tuple[PriorSAC, Training]:
    """Train SAC in the model; the agent returned holds the best checkpoint on the held-out
    episodes (evaluated every `every` transitions, default `cfg.eval_every`). `trial`
    (control/site_trial.py SiteTrial, or None) vetoes teachers the site finds too warm."""
    with torch_threads(cfg.threads) as (threads, why):
        # with no held-out episode there is nothing to choose a teacher on: the hand rules
        search = cfg.prior == "teacher" and len(source.data.val_starts) > 0
        teacher = choose_teacher(source, trial=trial) if search else None
        if teacher is not None:  # the agent runs on the teacher: its residual 0 is the teacher
            source = replace(source, rules=teacher.settings)
        agent, _ = make_agent(source, cfg)
        progress = Progress(report, every or cfg.eval_every, source, cfg.timesteps)
        agent.learn(total_timesteps=cfg.timesteps, callback=progress)
        chosen = progress.restore_best()
    told = teacher.to_dict() if teacher else None
    return agent, Training(progress.curve, chosen, threads, why, told)

"""The batched environment core: N zones stepped together inside an ensemble of PI-ModNNs.

One vector step is a few numpy and torch calls for all N envs (no Python loop over envs):
actions [-1, 1]^3 -> setpoints -> the site's clip (Table 2, Q_out <= Q_sup, minimum outdoor air
while occupied) -> zone load u = rho c_p Q_sup (T_sup - T_zone) -> every ensemble member's next
temperature from the same state -> the episode's member gives the next state, the members'
spread is the exploitation guard (reward minus lambda x spread, in degF like l_s).

All N episodes start and end together (192 steps from local midnight), so a reset re-draws all
of them: the start days and which member is the dynamics of each.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pipeline.constants import STEP_HOURS
from pipeline.control.episodes import EPISODE_STEPS, W_OCC, W_OUT, W_SOLAR, EpisodeData
from pipeline.control.reward import DEFAULT, F_PER_K, RewardTerms, RewardWeights, reward_terms
from pipeline.hvac import agent_io
from pipeline.hvac.ahu import clip_arrays, coil_deadband, mixed_temp_c, supply_load_w
from pipeline.hvac.comfort import bounds_array, occupied_array
from pipeline.hvac.energy import Plant, electric_power_w
from pipeline.hvac.prior_policy import PriorSettings
from pipeline.hvac.residual import on_rules
from pipeline.modnn.stepper import StepState, ZoneStepper
from pipeline.modnn.train import ModelBundle
from pipeline.modnn.windows import X
from pipeline.site.config import SiteConfig


@dataclass(frozen=True)
class AirSide:
    wanted: tuple[np.ndarray, np.ndarray, np.ndarray]  # setpoints the action asked for
    applied: tuple[np.ndarray, np.ndarray, np.ndarray]  # after the clip
    coil_load_w: np.ndarray
    zone_load_w: np.ndarray


def apply_action(
    action: np.ndarray, site: SiteConfig, temp_c: np.ndarray, t_out_c: np.ndarray, hour: np.ndarray
) -> AirSide:
    limits = site.actuators
    occupied = occupied_array(hour, site.comfort)
    wanted = agent_io.to_setpoints(action, limits, temp_c, t_out_c, occupied)
    applied = clip_arrays(*wanted, limits, occupied, min_outdoor_air=True)
    q_sup, q_out, t_set = applied
    t_mix = mixed_temp_c(q_sup, q_out, temp_c, t_out_c)
    t_sup = coil_deadband(t_set, t_mix)  # the clip's cut is l_a; the deadband is the AHU's own
    return AirSide(
        wanted, applied, supply_load_w(q_sup, t_sup, t_mix), supply_load_w(q_sup, t_sup, temp_c)
    )


def step_reward(
    weights: RewardWeights,
    site: SiteConfig,
    action: np.ndarray,
    prev_action: np.ndarray,
    temp_c: np.ndarray,
    t_out_c: np.ndarray,
    hour: np.ndarray,
    next_temp_c: np.ndarray,
    air: AirSide | None = None,
    margin_c: float = 0.0,
) -> tuple[RewardTerms, AirSide]:
    """Eq 10 for one step: the next temperature against the bounds of the next step's time,
    narrowed by `margin_c` on each side (training against a margin leaves room for the
    learned model's error; the evaluation always uses the site's own bounds)."""
    air = air or apply_action(action, site, temp_c, t_out_c, hour)
    plant = Plant.of(site.plant, site.actuators)
    low, high = bounds_array((hour + STEP_HOURS) % 24.0, site.comfort)
    low, high = low + margin_c, high - margin_c
    terms = reward_terms(
        weights,
        temp_c=next_temp_c,
        low_c=low,
        high_c=high,
        wanted=air.wanted,
        applied=air.applied,
        coil_load_w=air.coil_load_w,
        action=action,
        prev_action=prev_action,
        electric_w=electric_power_w(air.coil_load_w, air.applied[0], plant),
    )
    return terms, air


@dataclass
class StepOutput:
    obs: np.ndarray
    reward: np.ndarray
    truncated: bool
    terms: RewardTerms
    air: AirSide
    spread_c: np.ndarray
    next_temp_c: np.ndarray


@dataclass
class ZoneCore:
    data: EpisodeData
    bundles: list[ModelBundle]
    num_envs: int = 1
    weights: RewardWeights = DEFAULT
    penalty_per_f: float = 0.0  # lambda: reward cost per degF of ensemble spread
    action_support: bool = False  # hold actions inside the logged data's range
    seed: int = 0
    margin_c: float = 0.0  # comfort bounds narrowed by this in the reward (see step_reward)
    residual_scale: float = 0.0  # > 0: actions are residuals on the rules (hvac/residual.py)
    rules: PriorSettings | None = None  # the rules' settings (None: the hand rules)

    def __post_init__(self) -> None:
        if not self.bundles:
            raise ValueError("the environment needs at least one PI-ModNN")
        self.steppers = [ZoneStepper(b) for b in self.bundles]
        self.rng = np.random.default_rng(self.seed)
        self.support = self._support() if self.action_support else None
        self.t = 0
        self.starts = np.zeros(self.num_envs, dtype=np.int64)

    def _support(self) -> tuple[np.ndarray, np.ndarray]:
        rows = np.arange(self.data.spans.train.start, self.data.spans.train.stop)
        a = self.data.logged_actions(rows)
        a = a[np.isfinite(a).all(1)]
        return np.clip(a.min(0), -1, 1), np.clip(a.max(0), -1, 1)

    def seed_rng(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(
        self, starts: np.ndarray | None = None, members: np.ndarray | None = None
    ) -> np.ndarray:
        """New episodes: drawn start days and members, or the given ones (the held-out
        evaluation runs every validation day on every member)."""
        d = self.data
        if starts is None:
            self.starts = self.rng.choice(d.starts, size=self.num_envs)
            self.member = self.rng.integers(len(self.steppers), size=self.num_envs)
        else:
            assert members is not None and len(starts) == len(members) == self.num_envs
            self.starts, self.member = np.asarray(starts), np.asarray(members)
        history = torch.from_numpy(d.history(self.starts))
        future = torch.from_numpy(d.episode_disturbances(self.starts))
        self.states: list[StepState] = [
            s.precompute(s.begin(history), future) for s in self.steppers
        ]
        self.t = 0
        self.temp = d.features[self.starts, X].astype(float)
        prev = d.logged_actions(self.starts - 1)
        self.prev_action = np.where(np.isfinite(prev), np.clip(prev, -1, 1), 0.0)
        self.obs = self._obs(self.starts)
        return self.obs

    def _obs(self, rows: np.ndarray) -> np.ndarray:
        w = self.data.disturbances[rows]
        return agent_io.observation(
            self.temp,
            w[:, W_OUT],
            w[:, W_SOLAR],
            w[:, W_OCC],
            self.data.local_hour[rows],
            self.prev_action,
            self.data.site.comfort,
        )

    def _predict(self, u_w: np.ndarray, w: np.ndarray) -> np.ndarray:
        """(K, N) next temperature of every member from the current temperature."""
        u, wt, temp = (torch.from_numpy(np.asarray(v, np.float32)) for v in (u_w, w, self.temp))
        preds = []
        for k, stepper in enumerate(self.steppers):
            state = stepper.set_temp_c(self.states[k], temp)
            self.states[k], p = stepper.step(state, u, wt)
            preds.append(p.numpy().astype(float))
        return np.stack(preds)

    def step(self, action: np.ndarray) -> StepOutput:
        a = np.clip(np.asarray(action, dtype=float).reshape(self.num_envs, -1), -1.0, 1.0)
        if self.residual_scale > 0.0:
            site = self.data.site
            a = on_rules(self.obs, a, site.comfort, site.actuators, self.residual_scale, self.rules)
        if self.support is not None:
            a = np.clip(a, *self.support)
        rows = self.starts + self.t
        d = self.data
        hour, w = d.local_hour[rows], d.disturbances[rows]
        air = apply_action(a, d.site, self.temp, w[:, W_OUT], hour)
        preds = self._predict(air.zone_load_w, w)
        nxt = preds[self.member, np.arange(self.num_envs)]
        spread = preds.max(0) - preds.min(0)
        terms, _ = step_reward(
            self.weights,
            d.site,
            a,
            self.prev_action,
            self.temp,
            w[:, W_OUT],
            hour,
            nxt,
            air,
            self.margin_c,
        )
        reward = terms.total - self.penalty_per_f * spread * F_PER_K
        self.t += 1
        self.temp, self.prev_action = nxt, a
        obs = self.obs = self._obs(self.starts + self.t)
        return StepOutput(
            obs, reward.astype(np.float32), self.t >= EPISODE_STEPS, terms, air, spread, nxt
        )

"""A model-predictive peer: sampling-based MPC (the cross-entropy method) over the same PI-ModNN
ensemble the agent trains in, with the same objective and the site's clip.

Every hour (a knot of `hold` 15-minute steps): from the model's state at the measured zone
temperature, `samples` plans of one-hour moves over `horizon` steps (6 h by default) are drawn
around the previous plan (shifted by an hour; holding the current action is a candidate too),
rolled out
in every ensemble member at once on the batched stepper, and scored by the training reward
(electric kW, comfort, the clip's cut, smoothness; the members averaged, their spread
penalised as in training); the best `elites` re-centre the distribution, `iterations` times;
the first move of the final mean is applied for the hour. Between knots the model's state
still follows the site every step.

Forecasts: the disturbances (outdoor temperature, solar, occupancy, time of day) of the
coming steps are read from the clean table, i.e. perfect forecasts on the virtual site, whose
weather file and occupants are the data's; an upper bound for what a forecast would give.
The model's state follows the site: each step it is advanced with the applied zone load and
its temperature set to the measured one (the agent's environment warms it the same way).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch

from pipeline.control.core import apply_action, step_reward
from pipeline.control.episodes import W_OCC, W_OUT, W_SOLAR
from pipeline.control.reward import DEFAULT, F_PER_K, RewardWeights
from pipeline.hvac import agent_io
from pipeline.hvac.agent_io import setpoints
from pipeline.hvac.ahu import AhuAction, SiteObservation
from pipeline.hvac.comfort import local_hour
from pipeline.hvac.residual import on_rules
from pipeline.modnn.stepper import StepState, ZoneStepper
from pipeline.modnn.train import ModelBundle
from pipeline.modnn.windows import FEATURES, W_SLICE
from pipeline.site.config import SiteConfig

W_COLS = list(FEATURES)[W_SLICE]


@dataclass(frozen=True)
class MpcSettings:
    horizon: int = 24
    """steps planned ahead (24: 6 h)"""
    hold: int = 4
    """steps each planned action holds (the plan is horizon / hold knots: 6 one-hour moves;
    a step-by-step plan of 72 numbers is noise to a few dozen samples)"""
    samples: int = 64
    """action sequences drawn per iteration"""
    iterations: int = 3
    """cross-entropy re-fits per decision"""
    elites: int = 12
    """best sequences the distribution is re-fitted to"""
    init_std: float = 0.6
    """spread of the first draw around the shifted previous plan (normalised actions)"""
    min_std: float = 0.05
    penalty_per_f: float = 0.05
    """reward cost per degF of the members' spread, as the agent's exploitation guard"""
    residual_scale: float = 0.3
    """> 0: the plan is of residuals on the rules, as the agent's actions are
    (`hvac/residual.py`): each planned step runs the rules' action for that step's predicted
    state plus this times the plan, so the zero plan is the rules in closed loop and the
    search departs from them only where the model says it pays; 0: absolute actions"""
    seed: int = 0


class MpcController:
    """An hvac `Controller`: act() once per 15-minute step, in time order."""

    def __init__(
        self,
        bundles: list[ModelBundle],
        site: SiteConfig,
        clean: pd.DataFrame,
        settings: MpcSettings | None = None,
        weights: RewardWeights = DEFAULT,
    ) -> None:
        self.s = settings or MpcSettings()
        self.site, self.weights = site, weights
        self.steppers = [ZoneStepper(b) for b in bundles]
        self.encoder_len = bundles[0].config.encoder_len
        self.ts = pd.DatetimeIndex(pd.to_datetime(clean["ts_utc"], utc=True))
        self.features = clean[list(FEATURES)].to_numpy(float)
        local = self.ts.tz_convert(site.site.timezone)
        self.hours = local.hour.to_numpy(float) + local.minute.to_numpy(float) / 60.0
        self.rng = np.random.default_rng(self.s.seed)
        self.knots = max(1, self.s.horizon // self.s.hold)
        self.plan = np.zeros((self.knots, agent_io.N_ACTIONS))
        self.since_replan = 0
        self.prev = np.zeros(agent_io.N_ACTIONS)
        self.states: list[StepState] | None = None
        self.row = -1
        self.last_zone_load_w = 0.0
        self.seconds: list[float] = []

    # --- the model's state, following the site --------------------------------------------

    def _row_of(self, now: object) -> int:
        t = pd.Timestamp(now).tz_convert("UTC")  # type: ignore[arg-type]
        r = int(self.ts.searchsorted(t))
        if r >= len(self.ts) or abs((self.ts[r] - t).total_seconds()) > 60:
            raise ValueError(f"MPC: no clean-table row for {t} (its forecasts come from there)")
        return r

    def _w(self, rows: np.ndarray) -> np.ndarray:
        """Disturbance rows (held at the table's last row past its end)."""
        return self.features[np.minimum(rows, len(self.features) - 1)][:, W_SLICE]

    def _follow(self, row: int, temp_c: float) -> None:
        if self.states is None or row != self.row + 1:
            e = self.encoder_len
            if row - e + 1 < 0:
                raise ValueError("MPC: not enough measured history before the first step")
            hist = torch.from_numpy(self.features[row - e + 1 : row + 1][None]).float()
            self.states = [s.begin(hist) for s in self.steppers]
        else:
            w = torch.from_numpy(self._w(np.array([self.row]))).float()
            u = torch.tensor([self.last_zone_load_w], dtype=torch.float32)
            self.states = [
                s.step(st, u, w)[0] for s, st in zip(self.steppers, self.states, strict=True)
            ]
        t = torch.tensor([temp_c], dtype=torch.float32)
        self.states = [
            s.set_temp_c(st, t) for s, st in zip(self.steppers, self.states, strict=True)
        ]
        self.row = row

    # --- planning --------------------------------------------------------------------------

    def _returns(self, seqs: np.ndarray, temp_c: float) -> np.ndarray:
        """(M,) the training reward summed over the horizon for (M, H, 3) sequences, the
        members' mean minus the spread penalty."""
        assert self.states is not None
        m, h = seqs.shape[:2]
        rows = self.row + np.arange(h)
        w_all = self._w(rows)
        temps = [np.full(m, temp_c) for _ in self.steppers]
        states = [_expand(st, m) for st in self.states]
        prev = [np.repeat(self.prev[None], m, axis=0) for _ in self.steppers]
        total = np.zeros(m)
        for k in range(h):
            hour = np.full(m, self.hours[min(rows[k], len(self.hours) - 1)])
            w = np.repeat(w_all[k][None], m, axis=0)
            wt = torch.from_numpy(w).float()
            nxt, rewards, acts = [], [], []
            for i, stepper in enumerate(self.steppers):
                a = self._action(
                    seqs[:, k], temps[i], w[:, W_OUT], w[:, W_SOLAR], w[:, W_OCC], hour, prev[i]
                )
                air = apply_action(a, self.site, temps[i], w[:, 0], hour)
                state = stepper.set_temp_c(states[i], torch.from_numpy(temps[i]).float())
                states[i], p = stepper.step(state, torch.from_numpy(air.zone_load_w).float(), wt)
                n = p.numpy().astype(float)
                terms, _ = step_reward(
                    self.weights, self.site, a, prev[i], temps[i], w[:, 0], hour, n, air
                )
                nxt.append(n)
                rewards.append(terms.total)
                acts.append(a)
            spread = np.ptp(np.stack(nxt), axis=0)
            total += np.mean(rewards, axis=0) - self.s.penalty_per_f * spread * F_PER_K
            temps, prev = nxt, acts
        return total

    def _action(
        self,
        plan: np.ndarray,
        temp_c: np.ndarray,
        t_out_c: np.ndarray,
        solar: np.ndarray,
        occupancy: np.ndarray,
        hour: np.ndarray,
        prev: np.ndarray,
    ) -> np.ndarray:
        """(M, 3) actions a planned step runs: the plan itself, or the rules' action for that
        state and previous action plus the plan as a residual."""
        if self.s.residual_scale <= 0.0:
            return plan
        site = self.site
        obs = agent_io.observation(temp_c, t_out_c, solar, occupancy, hour, prev, site.comfort)
        return on_rules(obs, plan, site.comfort, site.actuators, self.s.residual_scale)

    def plan_action(self, temp_c: float) -> np.ndarray:
        """The current knot's action; at each knot's start (every `hold` steps) the plan is
        shifted by one knot and re-optimised from the measured state."""
        s = self.s
        if 0 < self.since_replan < s.hold:
            self.since_replan += 1
            return self.plan[0]
        mean = np.vstack([self.plan[1:], self.plan[-1:]]) if self.since_replan else self.plan
        self.since_replan = 0
        std = np.full_like(mean, s.init_std)
        # holding the current action is a candidate too; for residuals, the rules' own action
        keep = np.zeros_like(mean) + (0.0 if s.residual_scale > 0.0 else self.prev)
        for _ in range(s.iterations):
            knots = np.clip(
                mean + std * self.rng.standard_normal((s.samples, *mean.shape)), -1.0, 1.0
            )
            knots[0], knots[1] = mean, keep
            seqs = np.repeat(knots, s.hold, axis=1)[:, : s.horizon]
            ret = self._returns(seqs, temp_c)
            elite = knots[np.argsort(ret)[-s.elites :]]
            mean, std = elite.mean(0), np.maximum(elite.std(0), s.min_std)
        self.plan = mean
        self.since_replan += 1
        return mean[0]

    def act(self, obs: SiteObservation) -> AhuAction:
        t0 = time.perf_counter()
        row = self._row_of(obs.local_time)
        self._follow(row, obs.zone_temp_c)
        hour = local_hour(obs.local_time)
        a = self._action(
            np.clip(self.plan_action(obs.zone_temp_c), -1.0, 1.0)[None],
            np.array([obs.zone_temp_c]),
            np.array([obs.outdoor_temp_c]),
            np.array([obs.solar_w_m2]),
            np.array([float(obs.occupancy)]),
            np.array([hour]),
            self.prev[None],
        )[0]
        action = setpoints(
            a, hour, self.site.comfort, self.site.actuators, obs.zone_temp_c, obs.outdoor_temp_c
        )
        air = apply_action(
            a[None],
            self.site,
            np.array([obs.zone_temp_c]),
            np.array([obs.outdoor_temp_c]),
            np.array([hour]),
        )
        self.last_zone_load_w = float(air.zone_load_w[0])
        self.prev = a
        self.seconds.append(time.perf_counter() - t0)
        return action

    def seconds_per_decision(self) -> float:
        return float(np.mean(self.seconds)) if self.seconds else float("nan")


def _expand(state: StepState, m: int) -> StepState:
    """A batch-of-one state as m identical copies (the samples start from the same state)."""
    drive = None if state.drive is None else state.drive.expand(m, -1)
    return StepState(
        x=state.x.expand(m).clone(),
        m=state.m.expand(m).clone(),
        h=state.h.expand(-1, m, -1).contiguous(),
        t=state.t,
        drive=drive,
    )

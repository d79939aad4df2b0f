"""What the environment replays: the clean table of one regime as arrays, the episode starts
(local midnights), and the measured transitions of the train span for the hybrid replay buffer.

Episodes are `EPISODE_STEPS` (two days) long and start at local midnight. Each needs the
encoder's `encoder_len` measured rows before it in the same segment (no regime change, no long
gap). Training episodes lie in the train span; the held-out episodes that choose which
checkpoint ships lie in the validation span (their history may reach back into the train
span). No episode touches the test span that the closed-loop evaluation uses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from pipeline.constants import STEPS_PER_DAY
from pipeline.control.reward import RewardWeights
from pipeline.hvac import agent_io
from pipeline.hvac.comfort import occupied_array
from pipeline.modnn.windows import FEATURES, OCC, SOLAR, T_OUT, W_SLICE, Spans, X, segment_ids
from pipeline.site.config import SiteConfig

if TYPE_CHECKING:
    from pipeline.hvac.prior_policy import PriorSettings

EPISODE_STEPS = 2 * STEPS_PER_DAY  # paper Table A2: 2-day episodes
# columns of the disturbance rows (features[:, W_SLICE]), named from the window layout
W_OUT, W_SOLAR, W_OCC = (c - W_SLICE.start for c in (T_OUT, SOLAR, OCC))
AIR_SIDE = ("supply_airflow_m3s", "outdoor_airflow_m3s", "supply_temp_c")


@dataclass(frozen=True)
class EpisodeData:
    site: SiteConfig
    features: np.ndarray  # (R, len(FEATURES)) physical units
    local_hour: np.ndarray  # (R,) hours on the site's wall clock
    ts_utc: pd.DatetimeIndex
    starts: np.ndarray  # rows where a training episode may start (train span)
    air_side: np.ndarray  # (R, 3) logged Q_sup, Q_out, T_sup (NaN where not logged)
    encoder_len: int
    spans: Spans
    val_starts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """rows where a held-out episode starts (validation span): they choose the checkpoint"""

    @property
    def disturbances(self) -> np.ndarray:
        return self.features[:, W_SLICE]

    def history(self, starts: np.ndarray) -> np.ndarray:
        """(N, encoder_len, F): the measured rows up to and including each start."""
        e = self.encoder_len
        idx = starts[:, None] + np.arange(-e + 1, 1)[None, :]
        return self.features[idx]

    def episode_disturbances(self, starts: np.ndarray, steps: int = EPISODE_STEPS) -> np.ndarray:
        return self.disturbances[starts[:, None] + np.arange(steps)[None, :]]

    def logged_actions(self, rows: np.ndarray) -> np.ndarray:
        """(len(rows), 3) the logged air side as normalised actions (NaN where not logged)."""
        site, f = self.site, self.features
        return agent_io.from_setpoints(
            self.air_side[rows],
            site.actuators,
            f[rows, X],
            f[rows, T_OUT],
            occupied_array(self.local_hour[rows], site.comfort),
        )

    def start_days(self) -> list[str]:
        """Local dates of the possible episode starts (to show they avoid the test span)."""
        local = self.ts_utc.tz_convert(self.site.tz)
        return sorted({str(local[int(s)].date()) for s in self.starts})


def local_hours(ts_utc: pd.DatetimeIndex, tz: str) -> np.ndarray:
    local = ts_utc.tz_convert(tz)
    return (local.hour + local.minute / 60.0).to_numpy(dtype=float)


def episode_starts(
    clean: pd.DataFrame,
    spans: Spans,
    hours: np.ndarray,
    encoder_len: int,
    steps: int,
    span: str = "train",
) -> np.ndarray:
    """Local midnights whose history and whole episode lie in one segment, the episode inside
    `span` ("train" or "val")."""
    seg = segment_ids(clean)
    rows = np.arange(len(clean))
    first, last = rows - encoder_len + 1, rows + steps
    ok = np.isclose(hours, 0.0) & (first >= 0) & (last < len(clean))
    inside = getattr(spans, span)
    ok &= (rows >= inside.start) & (last <= inside.stop) & (first >= spans.train.start)
    ok[ok] &= (seg[first[ok]] == seg[rows[ok]]) & (seg[last[ok]] == seg[rows[ok]])
    ok[ok] &= seg[rows[ok]] >= 0
    return rows[ok]


def episode_data(
    clean: pd.DataFrame, spans: Spans, site: SiteConfig, encoder_len: int = STEPS_PER_DAY
) -> EpisodeData:
    ts = pd.DatetimeIndex(pd.to_datetime(clean["ts_utc"], utc=True))
    hours = local_hours(ts, site.site.timezone)
    starts = episode_starts(clean, spans, hours, encoder_len, EPISODE_STEPS)
    if len(starts) == 0:
        raise ValueError(
            "no episode fits: need local midnights with a day of history and two days of data "
            f"before the end of the train span ({spans.train.stop_ts})"
        )
    val_starts = episode_starts(clean, spans, hours, encoder_len, EPISODE_STEPS, span="val")
    air = np.stack(
        [clean[c].to_numpy(float) if c in clean else np.full(len(clean), np.nan) for c in AIR_SIDE],
        axis=-1,
    )
    return EpisodeData(
        site=site,
        features=clean[list(FEATURES)].to_numpy(dtype=float),
        local_hour=hours,
        ts_utc=ts,
        starts=starts,
        air_side=air,
        encoder_len=encoder_len,
        spans=spans,
        val_starts=val_starts,
    )


@dataclass(frozen=True)
class MeasuredTransitions:
    """(obs, action, reward, next_obs) of the logged operation, in the agent's units."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray


def logged_rows(data: EpisodeData) -> np.ndarray:
    """Rows k of the train span whose logged transition is complete: every feature at k and
    k + 1 (the next observation holds the next step's weather too) and the air side at k and
    k - 1 (the previous action)."""
    rows = np.arange(max(data.spans.train.start, 1), data.spans.train.stop - 1)
    f, air = data.features, data.air_side
    ok = np.isfinite(f[rows]).all(1) & np.isfinite(f[rows + 1]).all(1)
    ok &= np.isfinite(air[rows]).all(1) & np.isfinite(air[rows - 1]).all(1)
    return rows[ok]


def measured_transitions(data: EpisodeData, weights: RewardWeights) -> MeasuredTransitions:
    """The train span's logged steps as transitions: logged air side as actions (clipped to
    [-1, 1] as the policy's are), the measured next temperature, the same reward."""
    from pipeline.control.core import step_reward  # the one reward of the environment

    rows = logged_rows(data)
    f = data.features
    comfort = data.site.comfort
    act = np.clip(data.logged_actions(rows), -1.0, 1.0)
    prev = np.clip(data.logged_actions(rows - 1), -1.0, 1.0)
    w = f[rows, W_SLICE]
    obs = agent_io.observation(
        f[rows, X], w[:, W_OUT], w[:, W_SOLAR], w[:, W_OCC], data.local_hour[rows], prev, comfort
    )
    w1 = f[rows + 1, W_SLICE]
    nxt = agent_io.observation(
        f[rows + 1, X],
        w1[:, W_OUT],
        w1[:, W_SOLAR],
        w1[:, W_OCC],
        data.local_hour[rows + 1],
        act,
        comfort,
    )
    rewards = step_reward(
        weights,
        data.site,
        act,
        prev,
        f[rows, X],
        w[:, W_OUT],
        data.local_hour[rows],
        f[rows + 1, X],
    )[0].total
    return MeasuredTransitions(obs, act.astype(np.float32), rewards.astype(np.float32), nxt)


def as_residuals(
    m: MeasuredTransitions, site: SiteConfig, scale: float, rules: PriorSettings | None = None
) -> MeasuredTransitions:
    """The logged transitions for an agent whose actions are residuals on the rules
    (`hvac/residual.py`): each logged action as (action - rules) / scale, keeping only the
    transitions whose residual lies inside [-1, 1] (the others no residual can take)."""
    from pipeline.hvac.prior_policy import prior_action

    base = prior_action(m.obs, site.comfort, site.actuators, rules)
    r = (m.actions - base) / scale
    keep = (np.abs(r) <= 1.0).all(axis=1)
    return MeasuredTransitions(
        m.obs[keep], r[keep].astype(np.float32), m.rewards[keep], m.next_obs[keep]
    )

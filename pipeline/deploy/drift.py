"""Drift statistics: how well the production zone model still predicts the building.

From each local midnight after the model's training span, the model predicts the next day
(96 steps, free run from measured history); the day's MAE over its validation MAE is the
residual ratio. A run of `days` days above `threshold_ratio` is drift; its first day is the
suggested regime boundary (a change point on the daily MAE series), and the sensor decides
from these numbers alone.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from pipeline.constants import STEPS_PER_DAY


@dataclass(frozen=True)
class Residuals:
    daily: list[dict[str, Any]]  # date, mae_c, ratio
    val_mae_c: float
    threshold_ratio: float
    days_required: int
    streak_days: (
        int  # length of the latest long-enough run above the threshold (or the trailing one)
    )
    suggested_boundary: str | None  # local date where the streak began
    days_since_boundary: float  # clean days from the boundary to the end of the data
    last_ratio: float | None
    model_version: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def drifting(self) -> bool:
        return self.streak_days >= self.days_required

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Residuals:
        return cls(**d)


def day_starts(clean: pd.DataFrame, after: pd.Timestamp, tz: str, encoder_len: int) -> np.ndarray:
    """Rows of local midnights after `after` with a day of history and a whole day ahead."""
    ts = pd.DatetimeIndex(pd.to_datetime(clean["ts_utc"], utc=True))
    local = ts.tz_convert(tz)
    rows = np.arange(len(ts))
    ok = (local.hour == 0) & (local.minute == 0) & (ts >= after)
    ok &= (rows >= encoder_len - 1) & (rows + STEPS_PER_DAY <= len(ts) - 1)
    return rows[np.asarray(ok)]


def daily_mae(bundle: Any, clean: pd.DataFrame, starts: np.ndarray) -> np.ndarray:
    """MAE (degC) of the model's one-day free run from each start row (NaN where data is gone)."""
    import torch

    from pipeline.modnn.io import ZoneModel
    from pipeline.modnn.windows import FEATURES, X

    cfg = bundle.config
    e, d = cfg.encoder_len, cfg.decoder_len
    feats = clean[list(FEATURES)].to_numpy(np.float32)
    idx = starts[:, None] + np.arange(-e + 1, d + 1)[None, :]
    win = feats[idx]
    finite = np.isfinite(win).all(axis=(1, 2))
    out = np.full(len(starts), np.nan)
    if finite.any():
        with torch.no_grad():
            pred = ZoneModel(bundle)(torch.from_numpy(win[finite])).numpy()
        out[finite] = np.abs(pred - win[finite, e:, X]).mean(axis=1)
    return out


def _latest_run(daily: list[dict[str, Any]], threshold: float, required: int) -> tuple[int, int]:
    """(length, first index) of the latest run of days above `threshold` that is at least
    `required` long; else of the run still going at the end (possibly 0). Residuals arrive in
    batches as often as daily, so a drift that began and was followed by more days counts."""
    above = [row["ratio"] > threshold for row in daily]
    runs, start = [], None
    for i, a in enumerate([*above, False]):
        if a and start is None:
            start = i
        elif not a and start is not None:
            runs.append((i - start, start))
            start = None
    long_enough = [r for r in runs if r[0] >= required]
    if long_enough:
        return long_enough[-1]
    trailing = runs[-1] if runs and runs[-1][0] + runs[-1][1] == len(daily) else (0, len(daily))
    return trailing


def changepoint_boundary(daily: list[dict[str, Any]], min_size: int = 2) -> str | None:
    """The day the daily MAE series changes level, found by a change-point library rather than a
    streak rule: ruptures' binary segmentation with a least-squares cost, one break. Its answer
    is where the series splits best, not whether it changed (one break is always found), so the
    streak rule decides that there is drift and this names the day beside it. None with fewer
    than 2 x `min_size` days."""
    if len(daily) < 2 * min_size:
        return None
    import ruptures as rpt

    signal = np.array([row["mae_c"] for row in daily], dtype=float)[:, None]
    breaks = rpt.Binseg(model="l2", min_size=min_size, jump=1).fit(signal).predict(n_bkps=1)
    return str(daily[breaks[0]]["date"])


def residual_report(
    clean: pd.DataFrame,
    starts: np.ndarray,
    mae: np.ndarray,
    val_mae_c: float,
    threshold_ratio: float,
    days_required: int,
    tz: str,
    model_version: str = "",
) -> Residuals:
    ts = pd.DatetimeIndex(pd.to_datetime(clean["ts_utc"], utc=True))
    dates = [str(t.date()) for t in ts[starts].tz_convert(tz)]
    ratio = mae / max(val_mae_c, 1e-6)
    daily: list[dict[str, Any]] = [
        {"date": d, "mae_c": round(float(m), 4), "ratio": round(float(r), 3)}
        for d, m, r in zip(dates, mae, ratio, strict=True)
        if np.isfinite(m)
    ]
    streak, first = _latest_run(daily, threshold_ratio, days_required)
    boundary = daily[first]["date"] if streak else None
    since = 0.0
    if boundary is not None:
        start = pd.Timestamp(boundary).tz_localize(tz).tz_convert("UTC")
        since = float((ts[-1] - start) / pd.Timedelta(days=1))
    return Residuals(
        daily=daily,
        val_mae_c=float(val_mae_c),
        threshold_ratio=threshold_ratio,
        days_required=days_required,
        streak_days=streak,
        suggested_boundary=boundary,
        days_since_boundary=round(since, 2),
        last_ratio=daily[-1]["ratio"] if daily else None,
        model_version=model_version,
        extra={"changepoint_boundary": changepoint_boundary(daily)},
    )

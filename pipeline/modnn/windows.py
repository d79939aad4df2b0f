"""Chronological train/val/test spans and vectorised (history + horizon) windows.

A window is `encoder_len + decoder_len` consecutive 15-minute rows. The first `encoder_len` rows
are measured history (they set the model's initial condition); the last `decoder_len` rows are
the horizon the model predicts free-running. A window belongs to the span that holds its whole
horizon; its history may reach back before the span (it is measured input, never a target).
No window crosses a regime boundary or a long gap (`gap_flag == 2`).

Scaling is fitted on the TRAIN span only. Temperatures (zone and outdoor) share one affine
scaler, so `T_out - T_zone` keeps its physical meaning; the HVAC load is divided by a positive
factor only, so 0 W is exactly 0 in the model.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from pipeline.constants import STEP_MINUTES, STEPS_PER_DAY

STEP = pd.Timedelta(minutes=STEP_MINUTES)
# Feature order of the window tensors: x (zone temp), u (HVAC load), then disturbances w.
FEATURES: tuple[str, ...] = (
    "zone_temp_c",
    "hvac_load_w",
    "outdoor_temp_c",
    "solar_w_m2",
    "occupancy",
    "tod_sin",
    "tod_cos",
)
# column indices in the window tensors, derived from FEATURES so they cannot drift apart
X, U, T_OUT, SOLAR, OCC = (
    FEATURES.index(c)
    for c in ("zone_temp_c", "hvac_load_w", "outdoor_temp_c", "solar_w_m2", "occupancy")
)
W_SLICE = slice(T_OUT, len(FEATURES))  # disturbances: outdoor temp, solar, occupancy, time of day


SPAN_NAMES = ("train", "val", "test")


@dataclass(frozen=True)
class Span:
    """Half-open row range [start, stop) of the clean frame, with its time bounds."""

    name: str
    start: int
    stop: int
    start_ts: pd.Timestamp
    stop_ts: pd.Timestamp

    @property
    def n_rows(self) -> int:
        return self.stop - self.start

    @property
    def days(self) -> float:
        return self.n_rows / STEPS_PER_DAY

    @classmethod
    def from_dict(cls, name: str, d: dict[str, Any]) -> Span:
        return cls(
            name,
            int(d["start"]),
            int(d["stop"]),
            pd.Timestamp(d["start_ts"]),
            pd.Timestamp(d["stop_ts"]),
        )


@dataclass(frozen=True)
class Spans:
    train: Span
    val: Span
    test: Span

    def to_dict(self) -> dict[str, Any]:
        return {
            s.name: {
                "start": s.start,
                "stop": s.stop,
                "start_ts": s.start_ts.isoformat(),
                "stop_ts": s.stop_ts.isoformat(),
            }
            for s in self.all()
        }

    def all(self) -> tuple[Span, Span, Span]:
        return (self.train, self.val, self.test)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Spans:
        return cls(*[Span.from_dict(n, d[n]) for n in SPAN_NAMES])


@dataclass(frozen=True)
class RegimeWindows:
    """What `regime_windows` hands to the model chain: the spans of one regime of one clean
    table (pinned by its hash), with the window counts and the days asked for."""

    site: str
    regime: str
    spans: Spans
    windows: dict[str, int]
    days: dict[str, float]
    clean_sha256: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "site": self.site,
            "regime": self.regime,
            "spans": self.spans.to_dict(),
            "windows": self.windows,
            "days": self.days,
            "clean_sha256": self.clean_sha256,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RegimeWindows:
        return cls(
            site=d["site"],
            regime=d["regime"],
            spans=Spans.from_dict(d["spans"]),
            windows={k: int(v) for k, v in d["windows"].items()},
            days={k: float(v) for k, v in d["days"].items()},
            clean_sha256=d["clean_sha256"],
        )


def spans_from_edges(ts: pd.DatetimeIndex, edges: list[pd.Timestamp]) -> Spans:
    """Train/val/test spans between four time edges [t0, t1, t2, t3] of a sorted index."""
    idx = [int(ts.searchsorted(e)) for e in edges]  # unit-safe (parquet may hold µs)
    return Spans(
        *[Span(n, idx[i], idx[i + 1], edges[i], edges[i + 1]) for i, n in enumerate(SPAN_NAMES)]
    )


@dataclass(frozen=True)
class Scaler:
    """Affine temperature scaling and a purely multiplicative load scaling (fitted on TRAIN)."""

    temp_mean: float
    temp_std: float
    load_scale_w: float  # u_model = u_w / load_scale_w, so 0 W -> 0
    solar_scale: float
    occ_scale: float

    @classmethod
    def fit(cls, df: pd.DataFrame) -> Scaler:
        def pos(v: float, fallback: float) -> float:
            return float(v) if np.isfinite(v) and v > 0 else fallback

        t = df["zone_temp_c"].to_numpy(float)
        return cls(
            temp_mean=float(np.nanmean(t)),
            temp_std=pos(float(np.nanstd(t)), 1.0),
            load_scale_w=pos(float(np.nanmax(np.abs(df["hvac_load_w"].to_numpy(float)))), 1000.0),
            solar_scale=pos(float(np.nanmax(df["solar_w_m2"].to_numpy(float))), 1000.0),
            occ_scale=pos(float(np.nanmax(df["occupancy"].to_numpy(float))), 1.0),
        )

    def transform(self, df: pd.DataFrame) -> np.ndarray:
        """(rows, len(FEATURES)) float32 array in model units."""
        a = df[list(FEATURES)].to_numpy(np.float64).copy()
        a[:, X] = (a[:, X] - self.temp_mean) / self.temp_std
        a[:, T_OUT] = (a[:, T_OUT] - self.temp_mean) / self.temp_std
        a[:, U] = a[:, U] / self.load_scale_w
        a[:, SOLAR] = a[:, SOLAR] / self.solar_scale
        a[:, OCC] = a[:, OCC] / self.occ_scale
        return a.astype(np.float32)

    def temp_to_c(self, x: Any) -> Any:
        return x * self.temp_std + self.temp_mean

    def temp_from_c(self, t: Any) -> Any:
        return (t - self.temp_mean) / self.temp_std

    def load_to_model(self, watts: Any) -> Any:
        return watts / self.load_scale_w

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> Scaler:
        return cls(**d)


def segment_ids(clean_df: pd.DataFrame) -> np.ndarray:
    """Id of the contiguous run (same regime, no long gap) each row is in; -1 on long gaps."""
    gap = (
        clean_df["gap_flag"].to_numpy() == 2
        if "gap_flag" in clean_df
        else np.zeros(len(clean_df), bool)
    )
    regime = (
        clean_df["regime"].astype(str).to_numpy()
        if "regime" in clean_df
        else np.zeros(len(clean_df), str)
    )
    ts = pd.DatetimeIndex(clean_df["ts_utc"]).as_unit("ns")
    brk = np.zeros(len(clean_df), bool)
    brk[1:] = (
        (regime[1:] != regime[:-1])
        | (np.diff(ts.values.view(np.int64)) != STEP.value)
        | gap[1:]
        | gap[:-1]
    )
    seg = np.cumsum(brk)
    seg[gap] = -1
    return seg


def split_spans(
    clean_df: pd.DataFrame,
    train_days: float,
    val_days: float,
    test_days: float,
    regime: str | None = None,
) -> Spans:
    """Chronological train, then validation, then test spans, counted in days from the start.

    Days count from the first row of the clean data (or of `regime`, where given). Windows are
    later drawn only inside one regime and never across a long gap (see `make_windows`).
    """
    if min(train_days, val_days, test_days) <= 0:
        raise ValueError("train, validation and test days must all be > 0")
    required = {"ts_utc", *FEATURES}
    missing = sorted(required - set(clean_df.columns))
    if missing:
        raise ValueError(f"clean data lacks column(s) {', '.join(missing)}")
    ts = pd.DatetimeIndex(clean_df["ts_utc"]).as_unit("ns")
    if not ts.is_monotonic_increasing:
        raise ValueError("clean data must be sorted by ts_utc")
    first = 0
    if regime is not None:
        hits = np.flatnonzero(clean_df["regime"].astype(str).to_numpy() == regime)
        if hits.size == 0:
            raise ValueError(f"regime {regime!r} not in the clean data")
        first = int(hits[0])
    t0 = ts[first]
    bounds = np.cumsum([0.0, train_days, val_days, test_days])
    edges = [t0 + pd.Timedelta(days=float(d)) for d in bounds]
    if edges[-1] > ts[-1] + STEP:
        have = (ts[-1] + STEP - t0) / pd.Timedelta(days=1)
        raise ValueError(f"need {bounds[-1]:g} days of clean data, have {have:.1f}")
    return spans_from_edges(ts, edges)


def window_starts(
    clean_df: pd.DataFrame,
    span: Span,
    encoder_len: int = STEPS_PER_DAY,
    decoder_len: int = STEPS_PER_DAY,
) -> np.ndarray:
    """First rows of every valid window whose horizon lies inside `span` (every start step)."""
    seg = segment_ids(clean_df)
    n = encoder_len + decoder_len
    if len(seg) < n:
        return np.zeros(0, dtype=np.int64)
    # A window is valid when its first and last rows share a segment id >= 0: ids only grow.
    first = np.arange(len(seg) - n + 1)
    ok = (seg[first] == seg[first + n - 1]) & (seg[first] >= 0)
    horizon0 = first + encoder_len
    ok &= (horizon0 >= span.start) & (horizon0 + decoder_len <= span.stop)
    # The history of a training window stays inside the train span too: nothing leaks backwards.
    if span.name == "train":
        ok &= first >= span.start
    return first[ok].astype(np.int64)


def make_windows(features: np.ndarray, starts: np.ndarray, window_len: int) -> np.ndarray:
    """(N, window_len, F) copy of `features` rows, via a strided view (no Python loop)."""
    if starts.size == 0:
        return np.zeros((0, window_len, features.shape[1]), dtype=features.dtype)
    view = np.lib.stride_tricks.sliding_window_view(features, window_len, axis=0)  # (R, F, L)
    return np.ascontiguousarray(view[starts].transpose(0, 2, 1))


def prepare(
    clean_df: pd.DataFrame, spans: Spans, scaler: Scaler, encoder_len: int, decoder_len: int
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Window tensors and their start rows for train/val/test, in model units."""
    feats = scaler.transform(clean_df)
    out = {}
    for span in spans.all():
        starts = window_starts(clean_df, span, encoder_len, decoder_len)
        out[span.name] = (make_windows(feats, starts, encoder_len + decoder_len), starts)
    return out

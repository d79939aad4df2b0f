"""Spans and windows: chronological, never across a regime change or a long gap, train-only scaling."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.modnn.config import ModelConfig
from pipeline.modnn.windows import FEATURES, Scaler, make_windows, split_spans, window_starts


def _frame(days: int = 12, seed: int = 0) -> pd.DataFrame:
    n = days * 96
    rng = np.random.default_rng(seed)
    ts = pd.date_range("2024-06-01", periods=n, freq="15min", tz="UTC")
    return pd.DataFrame(
        {
            "ts_utc": ts,
            "zone_temp_c": 22 + rng.normal(0, 1, n),
            "outdoor_temp_c": 25 + rng.normal(0, 3, n),
            "solar_w_m2": rng.uniform(0, 800, n),
            "occupancy": rng.integers(0, 5, n).astype(float),
            "hvac_load_w": rng.uniform(-3000, 500, n),
            "tod_sin": 0.0,
            "tod_cos": 1.0,
            "regime": "a",
            "gap_flag": 0,
        }
    )


def test_spans_are_chronological_and_contiguous() -> None:
    sp = split_spans(_frame(), 6, 2, 3)
    assert (sp.train.start, sp.train.stop, sp.val.stop, sp.test.stop) == (0, 576, 768, 1056)
    assert sp.train.stop_ts == sp.val.start_ts


def test_spans_reject_too_little_data() -> None:
    with pytest.raises(ValueError, match="need 14 days"):
        split_spans(_frame(12), 10, 2, 2)


def test_every_start_step_and_no_leak_across_spans() -> None:
    df = _frame()
    sp = split_spans(df, 6, 2, 3)
    test = window_starts(df, sp.test, 96, 96)
    assert len(test) == sp.test.n_rows - 96 + 1  # every start step of the test span
    assert (test + 96 >= sp.test.start).all() and (test + 192 <= sp.test.stop).all()
    train = window_starts(df, sp.train, 96, 96)
    assert train.min() >= 0 and (train + 192 <= sp.train.stop).all()


def test_windows_never_cross_gap_or_regime() -> None:
    df = _frame()
    df.loc[700:703, "gap_flag"] = 2
    df.loc[700:703, FEATURES[0]] = np.nan
    df.loc[900:, "regime"] = "b"
    sp = split_spans(df, 6, 2, 3)
    for span in (sp.train, sp.val, sp.test):
        for s in window_starts(df, span, 96, 96):
            rows = df.iloc[s : s + 192]
            assert rows["regime"].nunique() == 1 and (rows["gap_flag"] < 2).all()


def test_make_windows_matches_slicing() -> None:
    feats = np.arange(50 * 3, dtype=np.float32).reshape(50, 3)
    starts = np.array([0, 7, 30])
    w = make_windows(feats, starts, 20)
    assert w.shape == (3, 20, 3)
    for k, s in enumerate(starts):
        assert np.array_equal(w[k], feats[s : s + 20])


def test_scaler_zero_load_stays_zero_and_uses_train_only() -> None:
    df = _frame()
    sp = split_spans(df, 6, 2, 3)
    df.loc[sp.test.start :, "zone_temp_c"] += 50  # a test-span shift must not move the scaler
    sc = Scaler.fit(df.iloc[sp.train.start : sp.train.stop])
    assert abs(sc.temp_mean - 22) < 0.2
    z = df.iloc[:3].copy()
    z["hvac_load_w"] = [0.0, 1000.0, -2000.0]
    u = sc.transform(z)[:, 1]
    assert u[0] == 0.0 and u[1] > 0 and u[2] == pytest.approx(-2 * u[1])


def test_config_flags() -> None:
    flags = {
        v: (c.structure, c.physics_loss, c.constrained)
        for v in ("pimodnn", "modnn_c", "modnn_l", "modnn_lc", "lstm")
        for c in [ModelConfig(variant=v)]
    }  # type: ignore[arg-type]
    assert flags == {
        "pimodnn": (True, True, True),
        "modnn_c": (True, True, False),
        "modnn_l": (True, False, True),
        "modnn_lc": (True, False, False),
        "lstm": (False, False, False),
    }
    with pytest.raises(ValueError):
        ModelConfig(variant="gru")  # type: ignore[arg-type]

"""Evaluate a fitted model on the test span: rolling accuracy, TRV sweep, Jacobian sign check."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import torch

from pipeline.consistency import metrics as M
from pipeline.constants import TRV_LEVELS_KW
from pipeline.modnn.train import ModelBundle, predict
from pipeline.modnn.windows import Spans, X, prepare

DEFAULT_LEVELS_KW = TRV_LEVELS_KW


@dataclass
class Evaluation:
    """The JSON-ready metrics and the arrays the plots need."""

    metrics: dict[str, Any]
    ts_start: np.ndarray  # horizon start time of each test window (UTC)
    pred_c: np.ndarray  # (N, D)
    meas_c: np.ndarray  # (N, D)
    sweep_c: np.ndarray  # (K, N, D)
    levels_kw: tuple[float, ...]
    mae_by_step_c: np.ndarray
    wrong_sign_map: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)


def _subsample(n: int, max_windows: int | None) -> np.ndarray:
    """Evenly spaced window indices (all of them when max_windows is None or >= n)."""
    if max_windows is None or max_windows >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max(1, max_windows)).round().astype(int))


@dataclass(frozen=True)
class _Computed:
    """What one pass over the test windows measured (model units converted to °C)."""

    starts: np.ndarray
    pred_c: np.ndarray
    meas_c: np.ndarray
    acc: dict[str, Any]
    levels: tuple[float, ...]
    sweep_c: np.ndarray
    trv: M.TRVResult
    wrong_sign: dict[str, Any]
    n_jacobian: int


def _test_windows(
    bundle: ModelBundle, clean_df: pd.DataFrame, spans: Spans, max_windows: int | None
) -> tuple[np.ndarray, np.ndarray]:
    cfg = bundle.config
    win_np, starts = prepare(clean_df, spans, bundle.scaler, cfg.encoder_len, cfg.decoder_len)[
        "test"
    ]
    if len(starts) == 0:
        raise ValueError(f"no complete {cfg.window_len}-step window in the test span")
    keep = _subsample(len(starts), max_windows)
    return win_np[keep], starts[keep]


def _measure(
    bundle: ModelBundle,
    win_np: np.ndarray,
    starts: np.ndarray,
    site_levels_kw: Sequence[float],
    jacobian: bool,
    jacobian_windows: int | None,
) -> _Computed:
    cfg, sc, model = bundle.config, bundle.scaler, bundle.model
    win = torch.from_numpy(win_np)
    pred_c = sc.temp_to_c(predict(model, win).numpy().astype(np.float64))
    meas_c = sc.temp_to_c(win_np[:, cfg.encoder_len :, X].astype(np.float64))
    levels = tuple(float(v) for v in site_levels_kw)
    sweep = M.response_sweep(model, win, [sc.load_to_model(lv * 1000.0) for lv in levels])
    sweep_c = sc.temp_to_c(sweep.numpy().astype(np.float64))
    ws: dict[str, Any] = {"wrong_sign_fraction": None, "jacobian_entries": 0}
    n_jac = 0
    if jacobian:
        jw = win[_subsample(len(win), jacobian_windows)]
        ws, n_jac = M.wrong_sign(M.horizon_jacobian(model, jw)), len(jw)
    return _Computed(
        starts,
        pred_c,
        meas_c,
        M.rolling_errors(pred_c, meas_c),
        levels,
        sweep_c,
        M.trv(sweep_c, levels),
        ws,
        n_jac,
    )


def _metrics(bundle: ModelBundle, spans: Spans, c: _Computed) -> dict[str, Any]:
    cfg, acc, t, ws = bundle.config, c.acc, c.trv, c.wrong_sign
    return {
        "variant": cfg.variant,
        "mae_c": acc["mae_c"],
        "rmse_c": acc["rmse_c"],
        "mae_by_lead_c": acc["mae_by_lead_c"],
        "rmse_by_lead_c": acc["rmse_by_lead_c"],
        "trv_ch": t.trv_ch,
        "trv_plus_ch": t.trv_plus_ch,
        "trv_minus_ch": t.trv_minus_ch,
        "trv_by_pair_ch": t.by_pair_ch,
        "trv_violating_windows": t.violating_windows,
        "levels_kw": list(c.levels),
        "wrong_sign_fraction": ws["wrong_sign_fraction"],
        "jacobian_entries": ws["jacobian_entries"],
        "jacobian_windows": c.n_jacobian,
        "n_test_windows": int(len(c.starts)),
        "horizon_steps": cfg.decoder_len,
        "spans": spans.to_dict(),
    }


def evaluate_full(
    bundle: ModelBundle,
    clean_df: pd.DataFrame,
    spans: Spans,
    site_levels_kw: Sequence[float] = DEFAULT_LEVELS_KW,
    *,
    max_windows: int | None = None,
    jacobian: bool = True,
    jacobian_windows: int | None = None,
) -> Evaluation:
    """Rolling accuracy, TRV sweep and Jacobian sign check over the test windows.

    Every start step of the test span is a window unless `max_windows` subsamples them evenly
    (for cheap per-epoch curves); `jacobian_windows` subsamples only the Jacobian check, and
    `jacobian=False` skips it (wrong_sign_fraction is then None).
    """
    cfg = bundle.config
    prev = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        win_np, starts = _test_windows(bundle, clean_df, spans, max_windows)
        c = _measure(bundle, win_np, starts, site_levels_kw, jacobian, jacobian_windows)
    finally:
        torch.set_num_threads(prev)
    ts = pd.DatetimeIndex(clean_df["ts_utc"]).to_numpy()
    d = cfg.decoder_len
    return Evaluation(
        metrics=_metrics(bundle, spans, c),
        ts_start=ts[c.starts + cfg.encoder_len],
        pred_c=c.pred_c,
        meas_c=c.meas_c,
        sweep_c=c.sweep_c,
        levels_kw=c.levels,
        mae_by_step_c=np.asarray(c.acc["mae_by_step_c"]),
        wrong_sign_map=np.asarray(c.wrong_sign.get("wrong_sign_map", np.zeros((d, d)))),
    )


def evaluate(
    model_bundle: ModelBundle,
    clean_df: pd.DataFrame,
    spans: Spans,
    site_levels_kw: Sequence[float] = DEFAULT_LEVELS_KW,
    *,
    levels_kw: Sequence[float] | None = None,
    max_windows: int | None = None,
    jacobian: bool = True,
) -> dict[str, Any]:
    """The machine-readable metrics (the issue's JSON keys); `levels_kw` aliases site_levels_kw."""
    levels = site_levels_kw if levels_kw is None else levels_kw
    return evaluate_full(
        model_bundle, clean_df, spans, levels, max_windows=max_windows, jacobian=jacobian
    ).metrics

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
from pipeline.modnn.windows import Spans, prepare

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
    cfg, sc, model = bundle.config, bundle.scaler, bundle.model
    prev = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        win_np, starts = prepare(clean_df, spans, sc, cfg.encoder_len, cfg.decoder_len)["test"]
        if len(starts) == 0:
            raise ValueError(f"no complete {cfg.window_len}-step window in the test span")
        keep = _subsample(len(starts), max_windows)
        win_np, starts = win_np[keep], starts[keep]
        win = torch.from_numpy(win_np)
        e = cfg.encoder_len
        pred_c = sc.temp_to_c(predict(model, win).numpy().astype(np.float64))
        meas_c = sc.temp_to_c(win_np[:, e:, 0].astype(np.float64))
        acc = M.rolling_errors(pred_c, meas_c)
        levels = tuple(float(v) for v in site_levels_kw)
        sweep = M.response_sweep(model, win, [sc.load_to_model(lv * 1000.0) for lv in levels])
        sweep_c = sc.temp_to_c(sweep.numpy().astype(np.float64))
        t = M.trv(sweep_c, levels)
        ws: dict[str, Any] = {"wrong_sign_fraction": None, "jacobian_entries": 0}
        n_jac = 0
        if jacobian:
            jw = win[_subsample(len(win), jacobian_windows)]
            ws, n_jac = M.wrong_sign(M.horizon_jacobian(model, jw)), len(jw)
    finally:
        torch.set_num_threads(prev)
    ts = pd.DatetimeIndex(clean_df["ts_utc"]).to_numpy()
    metrics = {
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
        "levels_kw": list(levels),
        "wrong_sign_fraction": ws["wrong_sign_fraction"],
        "jacobian_entries": ws["jacobian_entries"],
        "jacobian_windows": n_jac,
        "n_test_windows": int(len(starts)),
        "horizon_steps": cfg.decoder_len,
        "spans": spans.to_dict(),
    }
    d = cfg.decoder_len
    return Evaluation(
        metrics=metrics,
        ts_start=ts[starts + e],
        pred_c=pred_c,
        meas_c=meas_c,
        sweep_c=sweep_c,
        levels_kw=levels,
        mae_by_step_c=np.asarray(acc["mae_by_step_c"]),
        wrong_sign_map=np.asarray(ws.get("wrong_sign_map", np.zeros((d, d)))),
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

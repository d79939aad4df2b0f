"""Accuracy and physical-consistency metrics (DESIGN.md "Accuracy and consistency").

Arrays of predictions are (N windows, D horizon steps), one window per start step of the test
span, in degC. Steps are 15 minutes, so a sum of degC over steps divided by 4 is degC*h.

TRV (Temperature Response Violation), exact formula used here
--------------------------------------------------------------
The HVAC input over each test window's horizon is replaced by each fixed level
L_0 < L_1 < ... < L_{K-1} (default -4, -2, 0, +2, +4 kW) and the model rolls out T_k[n, i]
(window n, horizon step i). For each adjacent pair (L_k, L_{k+1}) more load must never give
a lower temperature, so the pair's violation is

    V_k = (1/4) * sum_{n, i} max(T_k[n, i] - T_{k+1}[n, i], 0)          [degC*h]

Following the paper's split (Eq 7-8: TRV+ checks inputs above the reference, TRV- inputs below),
with the reference level r = the level closest to 0 kW:
    TRV+ = sum of V_k over pairs with L_k >= L_r   (more heating gave a lower temperature)
    TRV- = sum of V_k over pairs with L_{k+1} <= L_r (more cooling gave a higher temperature)
    TRV  = TRV+ + TRV- = sum over all adjacent pairs.
Each V_k >= 0 and is 0 exactly when the response is monotone between those two levels.

Wrong-sign fraction
-------------------
J[n, i, j] = dT[n, i] / du[n, j] by autograd, for horizon inputs j that can affect step i
(j <= i: input j drives step j). The fraction of those (window, i, j) entries with J < 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from pipeline.constants import STEPS_PER_HOUR

LEADS = {"1h": 1, "6h": 6, "24h": 24}  # lead time in hours -> horizon step index h*4 - 1


def rolling_errors(pred_c: np.ndarray, meas_c: np.ndarray) -> dict[str, Any]:
    """MAE/RMSE over every (window, step) of the rolling free-run predictions, and by lead."""
    if pred_c.shape != meas_c.shape or pred_c.ndim != 2:
        raise ValueError(
            f"expected two (N, D) arrays of one shape, got {pred_c.shape} and {meas_c.shape}"
        )
    err = pred_c - meas_c
    mae_lead = np.abs(err).mean(0)
    rmse_lead = np.sqrt((err**2).mean(0))
    d = err.shape[1]
    return {
        "mae_c": float(np.abs(err).mean()),
        "rmse_c": float(np.sqrt((err**2).mean())),
        "mae_by_lead_c": {
            k: float(mae_lead[h * STEPS_PER_HOUR - 1])
            for k, h in LEADS.items()
            if h * STEPS_PER_HOUR <= d
        },
        "rmse_by_lead_c": {
            k: float(rmse_lead[h * STEPS_PER_HOUR - 1])
            for k, h in LEADS.items()
            if h * STEPS_PER_HOUR <= d
        },
        "mae_by_step_c": mae_lead,
        "rmse_by_step_c": rmse_lead,
    }


@dataclass(frozen=True)
class TRVResult:
    trv_ch: float
    trv_plus_ch: float
    trv_minus_ch: float
    by_pair_ch: dict[str, float]  # "L_k->L_k+1" in kW
    violating_windows: int


def trv(traj_c: np.ndarray, levels_kw: Sequence[float]) -> TRVResult:
    """TRV, TRV+ and TRV- in degC*h from (K levels, N, D) trajectories (formula in module doc)."""
    levels = np.asarray(levels_kw, dtype=float)
    if traj_c.shape[0] != len(levels) or len(levels) < 2:
        raise ValueError("need one trajectory per level and at least two levels")
    order = np.argsort(levels)
    levels, traj_c = levels[order], traj_c[order]
    ref = levels[np.argmin(np.abs(levels))]
    plus = minus = 0.0
    by_pair: dict[str, float] = {}
    bad = np.zeros(traj_c.shape[1], dtype=bool)
    for k in range(len(levels) - 1):
        gap = np.maximum(traj_c[k] - traj_c[k + 1], 0.0)  # lower load, higher temperature
        v = float(gap.sum()) / STEPS_PER_HOUR
        bad |= gap.max(axis=1) > 0
        by_pair[f"{levels[k]:g}->{levels[k + 1]:g}"] = v
        if levels[k] >= ref:
            plus += v
        else:
            minus += v
    return TRVResult(plus + minus, plus, minus, by_pair, int(bad.sum()))


def _lengths(model: nn.Module) -> tuple[int, int]:
    """(encoder_len, decoder_len) of a model built from a ModelConfig (its `cfg`)."""
    cfg: Any = model.cfg
    return int(cfg.encoder_len), int(cfg.decoder_len)


def response_sweep(
    model: nn.Module, win: Tensor, levels_model: Sequence[float], chunk: int = 2048
) -> Tensor:
    """(K, N, D) rollouts with the horizon's HVAC input held at each level (model units)."""
    model.eval()
    d = _lengths(model)[1]
    out = []
    with torch.no_grad():
        for level in levels_model:
            parts = []
            for i in range(0, win.shape[0], chunk):
                w = win[i : i + chunk]
                parts.append(model(w, torch.full((w.shape[0], d), float(level), dtype=w.dtype)))
            out.append(torch.cat(parts))
    return torch.stack(out)


def horizon_jacobian(model: nn.Module, win: Tensor, chunk: int = 512) -> Tensor:
    """(N, D, D) J[n, i, j] = dT[n, i] / du[n, j] over the horizon, by reverse-mode autograd.

    Windows are independent, so one backward pass of sum_n T[n, i] gives row i for every window;
    the D passes are batched (vmap over grad_outputs) where the ops allow, else looped.
    """
    model.eval()
    e_len, d = _lengths(model)
    rows = []
    for s in range(0, win.shape[0], chunk):
        w = win[s : s + chunk]
        u = w[:, e_len - 1 : e_len - 1 + d, 1].clone().requires_grad_(True)
        with torch.enable_grad():
            out = model(w, u)
            eye = torch.eye(d, dtype=out.dtype).unsqueeze(1).expand(d, out.shape[0], d)
            try:
                (g,) = torch.autograd.grad(out, u, grad_outputs=eye, is_grads_batched=True)
                rows.append(g.permute(1, 0, 2).detach())
                continue
            except RuntimeError:
                pass
            per = [torch.autograd.grad(out[:, i].sum(), u, retain_graph=True)[0] for i in range(d)]
        rows.append(torch.stack(per, 1).detach())
    return torch.cat(rows) if rows else win.new_zeros(0, d, d)


def wrong_sign(jac: Tensor) -> dict[str, Any]:
    """Share of (window, i, j <= i) Jacobian entries with dT/du < 0, and a (D, D) map of it."""
    d = jac.shape[-1]
    causal = torch.tril(torch.ones(d, d, dtype=torch.bool))
    neg = (jac < 0) & causal
    n_pairs = int(causal.sum()) * jac.shape[0]
    return {
        "wrong_sign_fraction": float(neg.sum()) / max(n_pairs, 1),
        "wrong_sign_entries": int(neg.sum()),
        "jacobian_entries": n_pairs,
        "wrong_sign_map": neg.double().mean(0).numpy() if jac.shape[0] else np.zeros((d, d)),
        "mean_jacobian": jac.mean(0).numpy() if jac.shape[0] else np.zeros((d, d)),
    }

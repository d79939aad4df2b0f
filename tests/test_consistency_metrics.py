"""Metric unit tests on hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.consistency.metrics import horizon_jacobian, rolling_errors, trv, wrong_sign


def test_rolling_errors_by_hand() -> None:
    meas = np.zeros((2, 96))
    pred = np.zeros((2, 96))
    pred[0, 3] = 2.0  # 1 h lead, window 0
    pred[1, 95] = -4.0  # 24 h lead, window 1
    out = rolling_errors(pred, meas)
    assert out["mae_c"] == pytest.approx(6.0 / 192)
    assert out["rmse_c"] == pytest.approx(np.sqrt(20.0 / 192))
    assert out["mae_by_lead_c"] == pytest.approx({"1h": 1.0, "6h": 0.0, "24h": 2.0})
    assert out["rmse_by_lead_c"]["24h"] == pytest.approx(np.sqrt(8.0))


def test_rolling_errors_rejects_shape_mismatch() -> None:
    with pytest.raises(ValueError):
        rolling_errors(np.zeros((2, 4)), np.zeros((2, 5)))


def test_trv_monotone_response_is_zero() -> None:
    levels = [-4, -2, 0, 2, 4]
    traj = np.stack([np.full((3, 8), 20.0 + lv) for lv in levels])
    r = trv(traj, levels)
    assert (r.trv_ch, r.trv_plus_ch, r.trv_minus_ch, r.violating_windows) == (0.0, 0.0, 0.0, 0)


def test_trv_by_hand() -> None:
    levels = [-4, -2, 0, 2, 4]
    traj = np.stack([np.full((2, 4), 20.0 + lv) for lv in levels])
    # +4 kW is 1 degC colder than +2 kW on 2 steps of window 0: 2 degC * 15 min = 0.5 degC*h (TRV+)
    traj[4, 0, :2] = traj[3, 0, :2] - 1.0
    # -4 kW is 0.8 degC warmer than -2 kW on all 4 steps of window 1: 3.2 / 4 = 0.8 degC*h (TRV-)
    traj[0, 1, :] = traj[1, 1, :] + 0.8
    r = trv(traj, levels)
    assert r.trv_plus_ch == pytest.approx(0.5)
    assert r.trv_minus_ch == pytest.approx(0.8)
    assert r.trv_ch == pytest.approx(1.3)
    assert r.by_pair_ch == pytest.approx({"-4->-2": 0.8, "-2->0": 0.0, "0->2": 0.0, "2->4": 0.5})
    assert r.violating_windows == 2


def test_trv_sorts_levels() -> None:
    traj = np.stack([np.full((1, 4), 21.0), np.full((1, 4), 20.0)])  # +2 kW then -2 kW: fine
    assert trv(traj, [2.0, -2.0]).trv_ch == 0.0
    assert trv(traj[::-1].copy(), [2.0, -2.0]).trv_ch == pytest.approx(1.0)  # 4 steps * 1 degC / 4


class _Toy(torch.nn.Module):
    """T[i] = a * sum_{j<=i} u[j]: a linear causal model with a known Jacobian."""

    def __init__(self, a: float, d: int):
        super().__init__()
        self.a = a
        self.cfg = type("C", (), {"encoder_len": 2, "decoder_len": d})()

    def forward(
        self, win: torch.Tensor, u: torch.Tensor | None = None, teacher_ratio: float = 1.0
    ) -> torch.Tensor:
        u = win[:, 1:-1, 1] if u is None else u
        return self.a * torch.cumsum(u, dim=1)


@pytest.mark.parametrize(("a", "frac"), [(0.5, 0.0), (-0.5, 1.0)])
def test_wrong_sign_fraction_by_hand(a: float, frac: float) -> None:
    d = 5
    jac = horizon_jacobian(_Toy(a, d), torch.randn(3, 2 + d, 7))
    expected = a * torch.tril(torch.ones(d, d))
    assert torch.allclose(jac, expected.expand(3, d, d))
    ws = wrong_sign(jac)
    assert ws["wrong_sign_fraction"] == frac
    assert ws["jacobian_entries"] == 3 * d * (d + 1) // 2

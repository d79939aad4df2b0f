"""Short smoke test on the real office data (skipped when ../shared/data is absent)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pipeline.datasets import link_office_csv, load_link_office

pytestmark = [pytest.mark.realdata, pytest.mark.slow]

if not link_office_csv().is_file():
    pytest.skip(f"real data set not found at {link_office_csv()}", allow_module_level=True)


@pytest.fixture(scope="module")
def fitted():
    from pipeline.modnn.config import ModelConfig
    from pipeline.modnn.train import fit
    from pipeline.modnn.windows import split_spans

    df = load_link_office()
    spans = split_spans(df, 10, 3, 3)
    lines = []
    cfg = ModelConfig(epochs=3, patience=10, seed=0)
    result = fit(df, spans, cfg, progress=lambda s, eta: lines.append((s, eta)))
    return df, spans, result, lines


def test_fit_runs_and_reports_progress(fitted) -> None:
    _, _, result, lines = fitted
    assert result.epochs == 3 and len(lines) == 3
    assert all(np.isfinite(s.train_loss) and s.seconds > 0 for s, _ in lines)
    assert result.history[-1].train_loss < result.history[0].train_loss  # it learns
    assert result.summary()["n_train_windows"] == 10 * 96 - 192 + 1


def test_evaluate_report_and_roundtrip(fitted, tmp_path) -> None:
    from pipeline.consistency.report import build_report, evaluate_full
    from pipeline.modnn.io import ZoneModel, load_bundle, save_bundle

    df, spans, result, _ = fitted
    ev = evaluate_full(result.bundle, df, spans, jacobian_windows=24)
    m = ev.metrics
    assert m["n_test_windows"] == 3 * 96 - 96 + 1
    assert m["mae_c"] < 3.0 and set(m["mae_by_lead_c"]) == {"1h", "6h", "24h"}
    assert m["trv_ch"] == 0.0 and m["wrong_sign_fraction"] == 0.0  # constrained: guaranteed
    data, md, pngs = build_report(ev, tmp_path / "report", result.summary())
    assert md.is_file() and len(pngs) == 4 and all(p.stat().st_size > 1000 for p in pngs)
    assert json.loads((tmp_path / "report" / "report.json").read_text())["variant"] == "pimodnn"

    save_bundle(result.bundle, tmp_path / "model")
    again = load_bundle(tmp_path / "model")
    wrapped, wrapped_again = ZoneModel(result.bundle), ZoneModel(again)
    x = wrapped.example_input(2)
    with torch.no_grad():
        assert torch.allclose(wrapped(x), wrapped_again(x))
        assert wrapped(x).shape == (2, 96)

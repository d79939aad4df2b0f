"""A fit is a function of its inputs: the same files, seed and thread count give the same numbers,
whatever else the site's warehouse holds; and the compiled step loop is the PyTorch one.

Exactness is structural here: both runs happen in this process with one torch thread, so every
float is summed in the same order. Across machines (other SIMD paths) numbers may differ; the
JSON records versions, threads and the step loop for that reason.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import torch

from pipeline.cli.fit import main
from pipeline.modnn import rollout
from pipeline.modnn.config import ModelConfig
from pipeline.modnn.model import build_model
from pipeline.modnn.windows import FEATURES
from pipeline.paths import PROJECT_ROOT

SITE = PROJECT_ROOT / "sites" / "link_office.toml"
# wall-clock numbers: the only keys allowed to differ between two identical fits
TIMINGS = {"train_seconds", "seconds_per_epoch", "train_windows_per_second"}


@pytest.mark.skipif(not rollout.available(), reason="no C compiler: the PyTorch loop is used")
@pytest.mark.parametrize("variant", ["pimodnn", "modnn_l", "modnn_c"])
@pytest.mark.parametrize("teacher_ratio", [1.0, 0.5])
def test_compiled_step_loop_matches_pytorch(variant: str, teacher_ratio: float) -> None:
    """Outputs and every gradient agree in float64 (only the summation order differs: 1e-10)."""
    model = build_model(ModelConfig(variant=variant, encoder_len=12, decoder_len=10)).double()  # type: ignore[arg-type]
    g = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype) * 0.7)
    win = torch.randn(6, 22, len(FEATURES), generator=g, dtype=torch.float64)
    weights = torch.linspace(0.1, 2.0, 60, dtype=torch.float64).reshape(6, 10)
    results = []
    for compiled in (True, False):
        model.compiled = compiled
        model.zero_grad()
        u = win[:, 11:21, 1].clone().requires_grad_(True)
        torch.manual_seed(3)  # the same encoder mixing mask on both paths
        y = model(win, u, teacher_ratio=teacher_ratio)
        (y * weights).sum().backward()
        grads = [torch.zeros_like(p) if p.grad is None else p.grad for p in model.parameters()]
        results.append((y.detach(), u.grad, [gr.clone() for gr in grads]))
    (y_c, du_c, g_c), (y_t, du_t, g_t) = results
    assert torch.allclose(y_c, y_t, rtol=0, atol=1e-10)
    assert torch.allclose(du_c, du_t, rtol=0, atol=1e-10)
    for a, b in zip(g_c, g_t, strict=True):
        assert torch.allclose(a, b, rtol=1e-10, atol=1e-10)


@pytest.mark.skipif(not rollout.available(), reason="no C compiler: the PyTorch loop is used")
@pytest.mark.parametrize("variant", ["pimodnn", "modnn_c"])
def test_compiled_jacobian_matches_pytorch(variant: str) -> None:
    """Row by row (one horizon step's gradient at a time, as the consistency check runs it),
    the compiled backward, which starts below the last non-zero output gradient, gives the
    PyTorch loop's Jacobian dT/du in float64."""
    from pipeline.consistency.metrics import horizon_jacobian

    model = build_model(ModelConfig(variant=variant, encoder_len=12, decoder_len=10)).double()  # type: ignore[arg-type]
    g = torch.Generator().manual_seed(11)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype) * 0.7)
    win = torch.randn(5, 22, len(FEATURES), generator=g, dtype=torch.float64)
    jac = []
    for compiled in (True, False):
        model.compiled = compiled
        jac.append(horizon_jacobian(model, win))
    assert torch.allclose(jac[0], jac[1], rtol=0, atol=1e-10)
    assert jac[0].abs().sum() > 0


def _fit_json(tmp: Path, data: Path, name: str) -> dict:
    out = tmp / f"{name}.json"
    rc = main(
        ["fit", "--site", str(SITE), "--data", str(data), "--quiet"]
        + ["--train-days", "6", "--val-days", "2", "--test-days", "2", "--epochs", "2"]
        + ["--seed", "3", "--threads", "1", "--json", str(out)]
    )
    assert rc == 0
    return {k: v for k, v in json.loads(out.read_text()).items() if k not in TIMINGS}


def _earlier_copy(src: Path, dst: Path, days: int) -> Path:
    """The same export, `days` earlier: another file of the same site, with other dates."""
    df = pd.read_csv(src)
    for col in (df.columns[0], "Time"):
        ts = pd.to_datetime(df[col], format="%m/%d/%Y %H:%M") - pd.Timedelta(days=days)
        df[col] = ts.dt.strftime("%m/%d/%Y %H:%M")
    df.to_csv(dst, index=False)
    return dst


@pytest.mark.realdata
@pytest.mark.slow
def test_same_seed_same_numbers_whatever_the_site_holds(link_csv: Path, tmp_path: Path) -> None:
    from pipeline.cli import main as cli_main

    first = _fit_json(tmp_path, link_csv, "first")
    assert _fit_json(tmp_path, link_csv, "second") == first  # every number, exactly
    # another file of the same site in its warehouse (earlier dates: it would move the spans)
    other = _earlier_copy(link_csv, tmp_path / "earlier.csv", days=60)
    assert cli_main(["ingest", "--site", str(SITE), str(other)]) == 0
    after = _fit_json(tmp_path, link_csv, "after_ingest")
    assert after == first
    prov = first["provenance"]
    assert prov["threads"] == 1 and prov["config"]["seed"] == 3 and len(prov["data_sha256"]) == 20
    assert set(prov["versions"]) >= {"python", "torch", "numpy", "pandas"}

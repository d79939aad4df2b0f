"""The one-step API for control reproduces the window rollout, and keeps its physics."""

from __future__ import annotations

import pytest
import torch

from pipeline.modnn.config import ModelConfig
from pipeline.modnn.io import ZoneModel
from pipeline.modnn.model import build_model
from pipeline.modnn.stepper import ZoneStepper
from pipeline.modnn.train import ModelBundle
from pipeline.modnn.windows import FEATURES, W_SLICE, Scaler, U, X

E = D = 96


def _bundle(seed: int, thermal_mass: bool = True) -> ModelBundle:
    cfg = ModelConfig(thermal_mass=thermal_mass)
    model = build_model(cfg).eval()
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():  # away from the initialisation, so every path carries weight
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.3)
    return ModelBundle(model, cfg, Scaler(23.0, 2.0, 3000.0, 800.0, 5.0))


def _windows(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    w = torch.zeros(n, E + D, len(FEATURES))
    w[..., X] = 23.0 + torch.randn(n, E + D, generator=g)
    w[..., U] = 2000.0 * torch.randn(n, E + D, generator=g)
    w[..., 2] = 25.0 + 3.0 * torch.randn(n, E + D, generator=g)
    w[..., 3] = 400.0 * torch.rand(n, E + D, generator=g)
    w[..., 4] = torch.randint(0, 6, (n, E + D), generator=g).float()
    angle = torch.arange(E + D) * 2 * torch.pi / 96
    w[..., 5], w[..., 6] = torch.sin(angle), torch.cos(angle)
    return w


@pytest.mark.parametrize(("mass", "precompute"), [(True, True), (True, False), (False, True)])
def test_step_reproduces_forward(mass: bool, precompute: bool) -> None:
    """Within 1e-5 degC over the whole 96-step horizon (float32 rounding of the same ops in
    another grouping; a real difference of the recurrence is orders of magnitude larger)."""
    bundle = _bundle(3, mass)
    win = _windows(8, 4)
    with torch.no_grad():
        expected = ZoneModel(bundle)(win)
    stepper = ZoneStepper(bundle)
    state = stepper.begin(win[:, :E])
    if precompute:
        state = stepper.precompute(state, win[:, E - 1 : E - 1 + D, W_SLICE])
    got = []
    for i in range(D):
        row = win[:, E - 1 + i]
        state, temp = stepper.step(state, row[:, U], row[:, W_SLICE])
        got.append(temp)
    assert (torch.stack(got, 1) - expected).abs().max().item() < 1e-5


def test_more_cooling_gives_a_lower_next_temperature() -> None:
    stepper = ZoneStepper(_bundle(5))
    win = _windows(16, 6)
    state = stepper.begin(win[:, :E])
    w = win[:, E - 1, W_SLICE]
    _, base = stepper.step(state, torch.full((16,), -1000.0), w)
    _, cooler = stepper.step(state, torch.full((16,), -3000.0), w)
    assert (cooler < base).all()


def test_unconstrained_variants_are_refused() -> None:
    cfg = ModelConfig(variant="modnn_c")
    bundle = ModelBundle(build_model(cfg), cfg, Scaler(23.0, 2.0, 3000.0, 800.0, 5.0))
    with pytest.raises(ValueError, match="constrained"):
        ZoneStepper(bundle)

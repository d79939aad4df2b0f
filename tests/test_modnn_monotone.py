"""The hard constraint: for the constrained variants no predicted temperature falls when any HVAC
input rises, for random parameters and inputs (hypothesis tries to break it)."""

from __future__ import annotations

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.consistency.metrics import horizon_jacobian, wrong_sign
from pipeline.modnn.config import ModelConfig, Variant
from pipeline.modnn.model import build_model
from pipeline.modnn.windows import FEATURES

E, D = (
    12,
    12,
)  # short encoder/decoder keep each example fast; the argument does not depend on length


def _randomised(
    variant: Variant,
    seed: int,
    scale: float,
    thermal_mass: bool,
    fb_hidden: int,
    gru_outdoor: bool = True,
    fb_slope_max: float = 1.5,
) -> torch.nn.Module:
    cfg = ModelConfig(
        variant=variant,
        encoder_len=E,
        decoder_len=D,
        thermal_mass=thermal_mass,
        fb_hidden=fb_hidden,
        gru_outdoor=gru_outdoor,
        fb_slope_max=fb_slope_max,
    )
    model = build_model(cfg).double().eval()
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():  # arbitrary raw parameters, far from the initialisation
        for p in model.parameters():
            p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype) * scale)
    return model


def _windows(seed: int, n: int, amp: float) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed + 1)
    return torch.randn(n, E + D, len(FEATURES), generator=g, dtype=torch.float64) * amp


params = st.tuples(
    st.sampled_from(["pimodnn", "modnn_l"]),
    st.integers(0, 2**31 - 1),
    st.floats(0.01, 6.0),  # parameter scale
    st.floats(0.1, 10.0),  # input amplitude
    st.booleans(),  # thermal mass state
    st.sampled_from([0, 1, 3]),  # f_B hidden units (0: a plain non-negative gain)
    st.booleans(),  # GRU sees outdoor temperature
    st.sampled_from([1.5, 30.0]),  # f_B's initial unit slopes (30: steep on/off units)
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params, st.integers(0, D - 1), st.floats(1e-3, 20.0))
def test_raising_any_load_never_lowers_any_temperature(p, step, delta) -> None:
    variant, seed, scale, amp, mass, fb_hidden, gru_outdoor, fb_slope_max = p
    model = _randomised(variant, seed, scale, mass, fb_hidden, gru_outdoor, fb_slope_max)
    win = _windows(seed, 8, amp)
    u = win[:, E - 1 : E - 1 + D, 1].clone()
    with torch.no_grad():
        base = model(win, u)
        u_up = u.clone()
        u_up[:, step] += delta
        up = model(win, u_up)
        whole = model(win, u + delta)  # raising every step at once
    assert torch.isfinite(base).all()
    # float64 rounding of a difference of nearby states is ~1e-15 relative; a real violation is not
    tol = 1e-9 * (1 + base.abs().max())
    assert (up - base).min() >= -tol
    assert (whole - base).min() >= -tol
    # steps before the raised input cannot move at all (causality)
    assert torch.equal(up[:, :step], base[:, :step])


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["pimodnn", "modnn_l"]), st.integers(0, 2**31 - 1), st.floats(0.01, 6.0))
def test_jacobian_is_non_negative_for_any_parameters(variant, seed, scale) -> None:
    model = _randomised(variant, seed, scale, True, 3, fb_slope_max=30.0 if seed % 2 else 1.5)
    jac = horizon_jacobian(model, _windows(seed, 6, 3.0))
    assert wrong_sign(jac)["wrong_sign_fraction"] == 0.0
    assert (
        torch.triu(torch.ones(D, D), 1).bool() & (jac != 0)
    ).sum() == 0  # no effect backwards in time


def test_encoder_history_load_also_monotone() -> None:
    """More heating in the measured history (through the encoder) cannot cool the forecast."""
    model = _randomised("pimodnn", 7, 2.0, True, 3)
    win = _windows(7, 16, 2.0)
    hotter = win.clone()
    hotter[:, : E - 1, 1] += 1.5
    with torch.no_grad():
        assert (model(hotter) - model(win)).min() >= -1e-9


@pytest.mark.parametrize("variant", ["modnn_c", "lstm"])
def test_unconstrained_variants_can_violate(variant: str) -> None:
    """The check has teeth: some random unconstrained model shows a wrong-sign derivative."""
    found = False
    for seed in range(20):
        model = build_model(ModelConfig(variant=variant, encoder_len=E, decoder_len=D)).double()  # type: ignore[arg-type]
        g = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            for prm in model.parameters():
                prm.copy_(torch.randn(prm.shape, generator=g, dtype=prm.dtype))
        if wrong_sign(horizon_jacobian(model, _windows(seed, 4, 2.0)))["wrong_sign_fraction"] > 0:
            found = True
            break
    assert found


def test_zero_load_is_zero_heat() -> None:
    f_b = _randomised("pimodnn", 3, 2.0, True, 3).get_submodule("f_b")
    with torch.no_grad():
        assert float(f_b(torch.zeros(5, dtype=torch.float64)).abs().max()) == 0.0
        assert float(f_b(torch.tensor([-1e-3], dtype=torch.float64))) < 0.0  # cooling cools


def test_the_step_loop_that_ran_is_the_compiled_one_where_a_compiler_is(monkeypatch) -> None:
    """These properties hold on whichever loop runs; this test says which one did: the C loop
    wherever a C compiler is on PATH (CI requires one), the PyTorch loop only without one or
    when THERMOPILOT_ROLLOUT=torch asks for it."""
    import os
    import shutil

    from pipeline.modnn.model import PIModNN

    ran: list[str] = []
    for name in ("_rollout_c", "_rollout_torch"):
        real = getattr(PIModNN, name)

        def spy(self, *a, _real=real, _name=name, **k):
            ran.append(_name)
            return _real(self, *a, **k)

        monkeypatch.setattr(PIModNN, name, spy)
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    forced = os.environ.get("THERMOPILOT_ROLLOUT") == "torch"
    model = _randomised("pimodnn", 3, 1.0, True, 3)
    with torch.no_grad():
        model(_windows(3, 4, 1.0))
    assert ran == ["_rollout_c" if compiler and not forced else "_rollout_torch"]

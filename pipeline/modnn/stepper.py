"""A trained PI-ModNN one 15-minute step at a time, batched over N episodes, for control.

`PIModNN.forward` rolls out whole windows. A controller's environment needs the same
recurrence step by step, with the load chosen by the agent at each step:

    state = stepper.begin(history)          # the 96-step encoder over measured rows -> state
    state, temp_c = stepper.step(state, u_w, w)   # one step: load [W], disturbances -> next degC

`history` holds the E measured rows up to and including the episode's first row (physical
units, columns `windows.FEATURES`); `w` the disturbances of the row the step starts from
(outdoor temp degC, solar W/m2, occupancy, tod sin, tod cos). The arithmetic is the one of
`PIModNN.forward` at inference (teacher ratio 1), so `step` reproduces `forward` to float32
rounding. Only constrained variants are supported: their GRU sees disturbances only, so
`precompute(state, w_seq)` runs it once per episode and each `step` is a handful of ops.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor

from pipeline.modnn.io import ZoneModel
from pipeline.modnn.model import PIModNN
from pipeline.modnn.train import ModelBundle
from pipeline.modnn.windows import FEATURES, T_OUT, W_SLICE, U, X


@dataclass(frozen=True)
class StepState:
    """Per-episode state in model units: air temperature x, thermal mass m, GRU state h, and
    (after `precompute`) the GRU drive of every later step, indexed by `t`."""

    x: Tensor  # (N,)
    m: Tensor  # (N,)
    h: Tensor  # (1, N, H)
    t: int = 0
    drive: Tensor | None = None  # (N, T): head(GRU(w)) for steps t = 0..T-1


class ZoneStepper:
    def __init__(self, bundle: ModelBundle) -> None:
        model = bundle.model
        if not isinstance(model, PIModNN) or model.gru is None:
            raise ValueError(
                f"variant {bundle.config.variant!r}: stepping needs a constrained PI-ModNN "
                "(its GRU sees disturbances only)"
            )
        self.model, self.cfg = model.eval(), bundle.config
        zone = ZoneModel(bundle)
        self.scale, self.shift = zone.scale, zone.shift  # physical -> model units, per feature
        self.temp_mean, self.temp_std = zone.temp_mean, zone.temp_std
        with torch.no_grad():
            self.k, self.c, self.b, self.d = (g.detach() for g in model.gains())
            self.fa = tuple(p.detach() for p in (*model.f_a.weights(), model.f_a.b1, model.f_a.b2))
            self.fb_w = tuple(p.detach() for p in model.f_b.weights())

    # --- units -------------------------------------------------------------------------
    def _model_units(self, rows: Tensor, cols: slice | int) -> Tensor:
        return rows * self.scale[cols] + self.shift[cols]

    def temp_c(self, x: Tensor) -> Tensor:
        return x * self.temp_std + self.temp_mean

    # --- the recurrence ------------------------------------------------------------------
    def _f_b(self, u: Tensor) -> Tensor:
        return self.model.f_b.map_zero_at_zero(u, *self.fb_w)

    def _advance(self, x: Tensor, m: Tensor, q_ext: Tensor, t_out: Tensor) -> tuple[Tensor, Tensor]:
        """One step of Eq 1 from the net external heat q_ext = f_B(u) + k T_out + g(h)."""
        q = q_ext - (self.k + self.c) * x + self.c * m
        dx = self.model.f_a.map(q, *self.fa)
        return x + dx, (1 - self.b - self.d) * m + self.b * x + self.d * t_out

    def _gru_drive(self, w: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        """head(GRU(w)) over (N, T, n_w) disturbances in model units, from state h."""
        out, h = self.model.gru(w[..., self.model.w_cols], h)  # type: ignore[misc]
        return self.model.head(out).squeeze(-1), h

    @torch.no_grad()
    def begin(self, history: Tensor) -> StepState:
        """Run the encoder over the E measured rows; the last row's temperature is the start."""
        e = self.cfg.encoder_len
        if history.shape[1] != e or history.shape[2] != len(FEATURES):
            raise ValueError(
                f"history must be (N, {e}, {len(FEATURES)}), got {tuple(history.shape)}"
            )
        z = self._model_units(history.float(), slice(None))
        n = z.shape[0]
        h = z.new_zeros(1, n, self.cfg.fe_hidden)
        g, h = self._gru_drive(z[:, : e - 1, W_SLICE], h)
        q_ext = self._f_b(z[:, : e - 1, U]) + self.k * z[:, : e - 1, T_OUT] + g
        x_meas = z[:, :, X]
        m = x_meas[:, 0]
        for t in range(e - 1):  # teacher ratio 1: the encoder's x is the measured one
            _, m = self._advance(x_meas[:, t], m, q_ext[:, t], z[:, t, T_OUT])
        return StepState(x=x_meas[:, e - 1], m=m, h=h)

    @torch.no_grad()
    def precompute(self, state: StepState, w_seq: Tensor) -> StepState:
        """The GRU drive of the next T steps from their disturbances (N, T, 5), physical."""
        w = self._model_units(w_seq.float(), W_SLICE)
        drive, _ = self._gru_drive(w, state.h)
        return replace(state, drive=drive, t=0)

    @torch.no_grad()
    def step(self, state: StepState, u_w: Tensor, w: Tensor) -> tuple[StepState, Tensor]:
        """One 15-minute step: load u [W] (N,), disturbances w (N, 5) physical -> next degC."""
        wz = self._model_units(w.float(), W_SLICE)
        if state.drive is not None:
            g, h = state.drive[:, state.t], state.h
        else:
            g, h = self._gru_drive(wz.unsqueeze(1), state.h)
            g = g[:, 0]
        u = self._model_units(u_w.float(), U)
        t_out = wz[:, T_OUT - W_SLICE.start]
        x, m = self._advance(state.x, state.m, self._f_b(u) + self.k * t_out + g, t_out)
        return StepState(x=x, m=m, h=h, t=state.t + 1, drive=state.drive), self.temp_c(x)

    def set_temp_c(self, state: StepState, temp_c: Tensor) -> StepState:
        """The state with its air temperature replaced (e.g. by a measured one)."""
        return replace(state, x=(temp_c.float() - self.temp_mean) / self.temp_std)

"""PI-ModNN time stepper (paper Eq 1) and the plain LSTM encoder-decoder baseline.

All models take a window tensor `win` of shape (N, L, F) in model units (see `windows.FEATURES`;
L = encoder_len + decoder_len) and return the predicted zone temperature over the horizon,
shape (N, decoder_len), also in model units. Row `E - 1` (E = encoder_len) is the last measured
row: the prediction of horizon step i (row E + i) is driven by the inputs of row E - 1 + i, so
the "HVAC input over the horizon" is `win[:, E-1:L-1, U]`; `u_horizon` replaces it.

Why the constrained PI-ModNN is monotone in u, for every parameter value
-------------------------------------------------------------------------
State s = (x, m): zone air temperature x and, optionally, a thermal-mass temperature m. One step:

    q  = f_B(u) + g(h) + k (T_out - x) + c (m - x)        # net heat into the air
    x' = x + f_A(q)
    m' = m + b (x - m) + d (T_out - m)
    h  = GRU over the disturbances w only (never x, never u)

with
    f_A(q) = sum_j a_j tanh(w_j q + b_j) + a_0,  a_j = softplus(.) >= 0, w_j = softplus(.) >= 0
    f_B(u) = sum_j p_j (tanh(v_j u + c_j) - tanh(c_j)),  p_j, v_j >= 0   (so f_B(0) = 0;
             with fb_hidden = 0 simply f_B(u) = p u, p >= 0)
    S      = sum_j a_j w_j                 (an upper bound of f_A', since 0 <= tanh' <= 1)
    (rho_k, rho_c, _) = 0.95 softmax(.),   k = rho_k / S,  c = rho_c / S
    (b, d, _)         = 0.95 softmax(.)

Then every partial derivative of one step is non-negative:
    dx'/du = f_A'(q) f_B'(u)               >= 0
    dx'/dx = 1 - f_A'(q) (k + c) >= 1 - S (k + c) = 1 - (rho_k + rho_c) >= 0.05
    dx'/dm = f_A'(q) c >= 0,   dm'/dx = b >= 0,   dm'/dm = 1 - b - d >= 0.05
and the GRU state h does not depend on x or u at all. So each step is an order-preserving map
of (x, m, u): non-decreasing in each argument, for finite increments too (integrate the
non-negative partials along the segment). A composition of order-preserving maps is
order-preserving, and the horizon starts from the measured temperature (a constant), so
raising u at any step s can only raise (x, m) at every later step: T[t] is non-decreasing in
u[s] for all s <= t, for any weights, with no clamping. The encoder runs the same step, so a
higher load in the history can only warm the thermal mass, and with it the forecast. The load is
scaled by a positive factor only, so 0 W is 0 and the sign of heating/cooling is kept.

The unconstrained variants (`modnn_c`, `modnn_lc`) use the same structure with plain weights,
and feed x into the GRU as the paper's f_E(x, w) does: nothing then controls the sign.
"""

from __future__ import annotations

import math
from typing import cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from pipeline.modnn import rollout
from pipeline.modnn.config import ModelConfig
from pipeline.modnn.windows import FEATURES, T_OUT, W_SLICE, U, X

N_W = len(FEATURES) - 2  # disturbance inputs: outdoor temp, solar, occupancy, tod_sin, tod_cos
_MARGIN = 0.95  # bound on the summed feedback gains: keeps dx'/dx >= 0.05 despite rounding


class ScalarNet(nn.Module):
    """R -> R, 1-H-1 with tanh: non-decreasing (weights >= 0) when `monotone`, else free."""

    def __init__(
        self,
        hidden: int,
        monotone: bool,
        zero_at_zero: bool,
        w1: float,
        w2: float,
        spread_max: float = 1.5,
    ):
        super().__init__()
        self.monotone, self.zero_at_zero, self.linear = monotone, zero_at_zero, hidden == 0
        if self.linear:  # hidden == 0: a (non-negative) gain, the simplest monotone map
            hidden, w1 = 1, w1 * w2
        # distinct units, deterministic: input slopes w1 x 0.5..spread_max (geometric beyond 1.5)
        if spread_max == 1.5 or hidden == 1:
            spread = torch.linspace(0.5, 1.5, hidden)
        else:
            spread = torch.logspace(math.log10(0.5), math.log10(spread_max), hidden)
        if monotone:  # raw parameters pass through softplus
            self.w1 = nn.Parameter(torch.log(torch.expm1(w1 * spread)))
            self.w2 = nn.Parameter(torch.log(torch.expm1(torch.full((hidden,), w2))))
        else:
            self.w1 = nn.Parameter(w1 * spread)
            self.w2 = nn.Parameter(torch.full((hidden,), w2))
        self.b1 = nn.Parameter(torch.linspace(-1.0, 1.0, hidden))
        self.b2 = nn.Parameter(torch.zeros(()))

    def weights(self) -> tuple[Tensor, Tensor]:
        if self.monotone:
            return F.softplus(self.w1), F.softplus(self.w2)
        return self.w1, self.w2

    def max_slope(self) -> Tensor:
        """Upper bound of |d out / d in| (tanh' <= 1)."""
        w1, w2 = self.weights()
        if self.linear:
            return w1[0].abs()
        return (w1 * w2).abs().sum()

    def forward(self, z: Tensor) -> Tensor:
        w1, w2 = self.weights()
        if self.zero_at_zero:  # f_B(0) = 0: no load, no heat
            return self.map_zero_at_zero(z, w1, w2)
        return self.map(z, w1, w2, self.b1, self.b2)

    def map(self, z: Tensor, w1: Tensor, w2: Tensor, b1: Tensor, b2: Tensor) -> Tensor:
        """The map with prepared weights (the rollout prepares them once, not every step)."""
        if self.linear:
            return z * w1[0] + b2
        return torch.tanh(torch.addcmul(b1, z.unsqueeze(-1), w1)) @ w2 + b2

    def map_zero_at_zero(self, z: Tensor, w1: Tensor, w2: Tensor) -> Tensor:
        """(tanh(w1 z + b1) - tanh(b1)) @ w2: each hidden unit is exactly 0 at z = 0 (the same
        b1 goes through the same tanh), so 0 W gives exactly 0 heat whatever order the CPU's
        kernels sum in. Subtracting a separately summed constant would leave rounding noise."""
        if self.linear:
            return z * w1[0]
        hidden = torch.tanh(torch.addcmul(self.b1, z.unsqueeze(-1), w1)) - torch.tanh(self.b1)
        return hidden @ w2


class PIModNN(nn.Module):
    """x[t+1] = x[t] + f_A(f_B(u[t]) + f_E(x[t], w[t])), with an encoder over measured history."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.constrained = cfg.constrained
        self.f_a = ScalarNet(cfg.fa_hidden, cfg.constrained, False, w1=0.5, w2=0.05)
        self.f_b = ScalarNet(
            cfg.fb_hidden, cfg.constrained, True, w1=1.0, w2=0.3, spread_max=cfg.fb_slope_max
        )
        # f_E: GRU disturbance module; the unconstrained variants also feed it x (paper f_E(x, w)).
        self.w_cols = slice(0 if cfg.gru_outdoor else 1, N_W)  # columns of w the GRU sees
        n_in = N_W - self.w_cols.start + (0 if cfg.constrained else 1)
        # x out of the GRU: one fused call over the whole sequence; x in: one cell per step.
        self.gru = nn.GRU(n_in, cfg.fe_hidden, batch_first=True) if cfg.constrained else None
        self.gru_cell = None if cfg.constrained else nn.GRUCell(n_in, cfg.fe_hidden)
        self.head = nn.Linear(cfg.fe_hidden, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        # Feedback gains as shares of the f_A slope bound (logits: envelope, mass, rest).
        self.gain_logits = nn.Parameter(torch.tensor([-1.0, -1.0, 0.0]))
        self.mass_logits = nn.Parameter(torch.tensor([-3.0, -5.0, 0.0]))
        # Run the step loop in C (rollout.py) where it is built; False: the PyTorch loop.
        self.compiled = True

    def gains(self) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(k, c, b, d): envelope and mass conductances seen by the air; mass couplings."""
        s = self.f_a.max_slope().clamp_min(1e-6)  # S > 0 unless all weights underflow
        rho = _MARGIN * torch.softmax(self.gain_logits, 0)
        mass = _MARGIN * torch.softmax(self.mass_logits, 0)
        if not self.cfg.thermal_mass:
            return rho[0] / s, rho[0] * 0.0, mass[0] * 0.0, mass[0] * 0.0
        return rho[0] / s, rho[1] / s, mass[0], mass[1]

    def forward(
        self, win: Tensor, u_horizon: Tensor | None = None, teacher_ratio: float = 1.0
    ) -> Tensor:
        e_len, n_steps = self.cfg.encoder_len, win.shape[1] - 1
        u = win[:, :n_steps, U]
        if u_horizon is not None:
            u = torch.cat([u[:, : e_len - 1], u_horizon], dim=1)
        x_meas, t_out, w = (
            win[:, :, X],
            win[:, :n_steps, T_OUT],
            win[:, :n_steps, W_SLICE][..., self.w_cols],
        )
        k, c, b, d = self.gains()
        # Everything that does not depend on the state is computed for all steps at once:
        # f_B(u) (u alone), the GRU's input gates over w and the outdoor terms.
        drive = self.f_b(u) + k * t_out
        keep = None
        if teacher_ratio < 1.0:  # encoder input mixes measured and predicted temperature
            keep = torch.rand_like(x_meas[:, :e_len]) < teacher_ratio
        if self.compiled and not self.f_a.linear and rollout.available():
            return self._rollout_c(drive, d * t_out, x_meas[:, :n_steps], keep, w, (k, c, b, d))
        return self._rollout_torch(drive, d * t_out, x_meas, keep, w, (k, c, b, d))

    def _rollout_c(
        self,
        drive: Tensor,
        mass_drive: Tensor,
        x_meas: Tensor,
        keep: Tensor | None,
        w: Tensor,
        gains: tuple[Tensor, Tensor, Tensor, Tensor],
    ) -> Tensor:
        """The step loop in C (rollout.py): the same step as _rollout_torch, term by term."""
        if self.gru is not None:  # constrained: the GRU sees w only
            g = self.gru
            names = ("weight_ih_l0", "bias_ih_l0", "weight_hh_l0", "bias_hh_l0")
            w_ih, b_ih, w_hh, b_hh = (cast(Tensor, getattr(g, n)) for n in names)
            wx = None
        else:  # unconstrained: column 0 of the cell's input weights multiplies x
            assert self.gru_cell is not None
            cell = self.gru_cell
            w_ih, b_ih, w_hh, b_hh = (
                cell.weight_ih[:, 1:],
                cell.bias_ih,
                cell.weight_hh,
                cell.bias_hh,
            )
            wx = cell.weight_ih[:, 0]
        w1, w2 = self.f_a.weights()
        return rollout.rollout(
            drive,
            mass_drive,
            x_meas,
            keep,
            self.cfg.encoder_len,
            gru=(w, w_ih, b_ih, wx, w_hh, b_hh),
            head=(self.head.weight[0], self.head.bias[0]),
            f_a=(w1, w2, self.f_a.b1, self.f_a.b2),
            gains=gains,
        )

    def _rollout_torch(
        self,
        drive: Tensor,
        mass_drive: Tensor,
        x_meas: Tensor,
        keep: Tensor | None,
        w: Tensor,
        gains: tuple[Tensor, Tensor, Tensor, Tensor],
    ) -> Tensor:
        """The step loop in PyTorch ops (the reference for the C loop, and its fallback)."""
        e_len, n_steps = self.cfg.encoder_len, drive.shape[1]
        k, c, b, d = gains
        h = drive.new_zeros(drive.shape[0], self.cfg.fe_hidden)
        if self.gru is not None:
            drive = drive + self.head(self.gru(w)[0]).squeeze(-1)
        drive_t, md_t, w_t, x_t = (
            drive.unbind(1),
            mass_drive.unbind(1),
            w.unbind(1),
            x_meas.unbind(1),
        )
        keep_t = None if keep is None else keep.unbind(1)
        w1, w2 = self.f_a.weights()
        b1, b2 = self.f_a.b1, self.f_a.b2
        x, m = x_t[0], x_t[0]
        preds = []
        for t in range(n_steps):
            if t == e_len - 1:
                x = x_t[t]  # the initial condition of the horizon is measured
            elif t < e_len - 1:
                x = x_t[t] if keep_t is None else torch.where(keep_t[t], x_t[t], x)
            q = drive_t[t] - (k + c) * x + c * m
            if self.gru_cell is not None:  # unconstrained: x enters the GRU
                h = self.gru_cell(torch.cat([x.unsqueeze(-1), w_t[t]], -1), h)
                q = q + self.head(h).squeeze(-1)
            dx = self.f_a.map(q, w1, w2, b1, b2)
            x, m = x + dx, (1 - b - d) * m + b * x + md_t[t]
            if t >= e_len - 1:
                preds.append(x)
        return torch.stack(preds, dim=1)


class LSTMBaseline(nn.Module):
    """Plain encoder-decoder LSTM: no structure, no physics loss, no constraint."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = nn.LSTM(len(FEATURES), cfg.lstm_hidden, batch_first=True)
        self.decoder = nn.LSTM(len(FEATURES) - 1, cfg.lstm_hidden, batch_first=True)
        self.head = nn.Linear(cfg.lstm_hidden, 1)

    def forward(
        self, win: Tensor, u_horizon: Tensor | None = None, teacher_ratio: float = 1.0
    ) -> Tensor:
        e_len, n_steps = self.cfg.encoder_len, win.shape[1] - 1
        _, state = self.encoder(win[:, : e_len - 1])
        dec = win[:, e_len - 1 : n_steps, 1:]  # u and w that drive the horizon
        if u_horizon is not None:
            dec = torch.cat([u_horizon.unsqueeze(-1), dec[..., 1:]], dim=-1)
        out, _ = self.decoder(dec, state)
        return win[:, e_len - 1, X].unsqueeze(-1) + self.head(out).squeeze(-1)


def build_model(cfg: ModelConfig) -> nn.Module:
    return PIModNN(cfg) if cfg.structure else LSTMBaseline(cfg)

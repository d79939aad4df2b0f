"""Training: full 96-step free-run rollouts, chronological early stopping, seeded, one thread."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor, nn

from pipeline.modnn.config import ModelConfig
from pipeline.modnn.model import build_model
from pipeline.modnn.windows import Scaler, Spans, U, X, prepare


@dataclass(frozen=True)
class EpochStats:
    epoch: int
    train_loss: float
    val_loss: float
    val_mae_c: float
    seconds: float
    best: bool


@dataclass
class ModelBundle:
    """Everything needed to predict: the module (model units), its config and its scaler."""

    model: nn.Module
    config: ModelConfig
    scaler: Scaler


@dataclass
class FitResult:
    bundle: ModelBundle
    history: list[EpochStats] = field(default_factory=list)
    best_epoch: int = 0
    train_seconds: float = 0.0
    n_train_windows: int = 0
    n_val_windows: int = 0
    stopped_early: bool = False

    @property
    def epochs(self) -> int:
        return len(self.history)

    @property
    def windows_per_epoch(self) -> int:
        cap = self.bundle.config.max_train_windows
        return self.n_train_windows if cap is None else min(cap, self.n_train_windows)

    def summary(self) -> dict[str, Any]:
        n = max(self.epochs, 1)
        return {
            "variant": self.bundle.config.variant,
            "epochs": self.epochs,
            "best_epoch": self.best_epoch,
            "train_seconds": round(self.train_seconds, 3),
            "seconds_per_epoch": round(self.train_seconds / n, 4),
            "train_windows_per_second": round(
                self.windows_per_epoch * n / max(self.train_seconds, 1e-9), 1
            ),
            "n_train_windows": self.n_train_windows,
            "n_val_windows": self.n_val_windows,
            "stopped_early": self.stopped_early,
        }


# progress(stats, eta_seconds): eta is the time left if validation stops improving now.
Progress = Callable[[EpochStats, float], None]
# epoch_hook(epoch, bundle): sees the current (not the best) weights after each epoch.
EpochHook = Callable[[int, "ModelBundle"], None]


def physics_loss(
    pred: Tensor, meas: Tensor, last: Tensor, alpha: float, weight: Tensor | None = None
) -> Tensor:
    """MSE(T) + alpha * mean|dT_meas - dT_pred| (paper Eq 2-4); `last` is the measured x[t0-1].
    `weight` (N,) weights the windows (a weighted mean over windows); None: all alike."""
    if weight is None:
        mse = torch.mean((pred - meas) ** 2)
        if alpha == 0.0:
            return mse
        d_pred = torch.diff(torch.cat([last.unsqueeze(1), pred], 1), dim=1)
        d_meas = torch.diff(torch.cat([last.unsqueeze(1), meas], 1), dim=1)
        return mse + alpha * torch.mean(torch.abs(d_meas - d_pred))
    per = torch.mean((pred - meas) ** 2, 1)
    if alpha != 0.0:
        d_pred = torch.diff(torch.cat([last.unsqueeze(1), pred], 1), dim=1)
        d_meas = torch.diff(torch.cat([last.unsqueeze(1), meas], 1), dim=1)
        per = per + alpha * torch.mean(torch.abs(d_meas - d_pred), 1)
    return torch.sum(per * weight) / torch.sum(weight)


def off_weights(win: Tensor, cfg: ModelConfig, scaler: Scaler) -> Tensor | None:
    """1 + cfg.hvac_off_weight * (share of the window's horizon inputs with the HVAC off,
    |load| < cfg.hvac_off_w): the rare free-floating periods count more in the loss. The load
    only weights the loss; the model never sees it outside f_B, so the sign proof is unchanged."""
    if cfg.hvac_off_weight == 0.0:
        return None
    e_len = cfg.encoder_len
    u = win[:, e_len - 1 : win.shape[1] - 1, U]
    off = (u.abs() < scaler.load_to_model(cfg.hvac_off_w)).to(win.dtype).mean(1)
    return 1.0 + cfg.hvac_off_weight * off


def _targets(win: Tensor, e_len: int) -> tuple[Tensor, Tensor]:
    return win[:, e_len:, X], win[:, e_len - 1, X]


def predict(
    model: nn.Module, win: Tensor, u_horizon: Tensor | None = None, chunk: int = 4096
) -> Tensor:
    """Free-run horizon predictions (model units), no grad, in chunks of windows."""
    model.eval()
    with torch.no_grad():
        outs = [
            model(win[i : i + chunk], None if u_horizon is None else u_horizon[i : i + chunk])
            for i in range(0, win.shape[0], chunk)
        ]
    return torch.cat(outs) if outs else win.new_zeros(0, win.shape[1])


class FitFailed(ValueError):
    """A fit that learned nothing: no window to train on, or a loss that is not finite. No
    model comes out of it (nothing is saved or registered)."""


def fit(
    clean_df: pd.DataFrame,
    spans: Spans,
    config: ModelConfig | None = None,
    progress: Progress | None = None,
    epoch_hook: EpochHook | None = None,
) -> FitResult:
    """Train `config.variant` on spans.train, early-stop on spans.val, return the best state.

    `progress` gets each epoch's stats and an ETA; `epoch_hook` the current model (e.g. for
    per-epoch TRV curves; its time is not counted in train_seconds).
    """
    cfg = config or ModelConfig()
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        return _fit(clean_df, spans, cfg, progress, epoch_hook)
    finally:
        torch.set_num_threads(prev_threads)


def _fit(
    clean_df: pd.DataFrame,
    spans: Spans,
    cfg: ModelConfig,
    progress: Progress | None,
    hook: EpochHook | None,
) -> FitResult:
    torch.manual_seed(cfg.seed)  # initialisation and the encoder's mixing mask
    gen = torch.Generator().manual_seed(cfg.seed)
    scaler = Scaler.fit(clean_df.iloc[spans.train.start : spans.train.stop])
    data = prepare(clean_df, spans, scaler, cfg.encoder_len, cfg.decoder_len)
    train_w, val_w = torch.from_numpy(data["train"][0]), torch.from_numpy(data["val"][0])
    if len(train_w) == 0 or len(val_w) == 0:
        raise ValueError(
            f"no complete {cfg.window_len}-step window in the "
            f"{'training' if len(train_w) == 0 else 'validation'} span"
        )
    if cfg.max_train_windows is not None and cfg.max_train_windows < 1:
        raise FitFailed(f"max_train_windows = {cfg.max_train_windows}: no window to train on")
    model = build_model(cfg)
    opt = torch.optim.Adam(_param_groups(model, cfg), lr=cfg.lr)
    alpha = cfg.alpha if cfg.physics_loss else 0.0
    e_len = cfg.encoder_len
    y_val, last_val = _targets(val_w, e_len)
    train_wt = off_weights(train_w, cfg, scaler)
    result = FitResult(
        ModelBundle(model, cfg, scaler), n_train_windows=len(train_w), n_val_windows=len(val_w)
    )
    best_loss, best_state, bad = float("inf"), _state(model), 0
    t_start, hook_seconds = time.perf_counter(), 0.0
    for epoch in range(1, cfg.epochs + 1):
        t0 = time.perf_counter()
        model.train()
        perm = torch.randperm(len(train_w), generator=gen)
        if cfg.max_train_windows is not None:
            perm = perm[: cfg.max_train_windows]
        total = 0.0
        for i in range(0, len(perm), cfg.batch_size):
            idx = perm[i : i + cfg.batch_size]
            batch = train_w[idx]
            y, last = _targets(batch, e_len)
            pred = model(batch, teacher_ratio=cfg.encoder_teacher_ratio)
            loss = physics_loss(pred, y, last, alpha, None if train_wt is None else train_wt[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            total += float(loss.detach()) * len(batch)
        if not np.isfinite(total):
            raise FitFailed(
                f"the training loss is not finite at epoch {epoch} (alpha {cfg.alpha:g}, "
                f"lr {cfg.lr:g}): the model learned nothing"
            )
        pred_val = predict(model, val_w)
        val_loss = float(physics_loss(pred_val, y_val, last_val, alpha))
        val_mae = float(torch.mean(torch.abs(pred_val - y_val))) * scaler.temp_std
        improved = np.isfinite(val_loss) and val_loss < best_loss
        if improved:
            best_loss, best_state, bad, result.best_epoch = val_loss, _state(model), 0, epoch
        else:
            bad += 1
        stats = EpochStats(
            epoch, total / len(train_w), val_loss, val_mae, time.perf_counter() - t0, improved
        )
        result.history.append(stats)
        if hook is not None:
            t_hook = time.perf_counter()
            hook(epoch, result.bundle)
            hook_seconds += time.perf_counter() - t_hook
        elapsed = time.perf_counter() - t_start - hook_seconds
        if progress is not None:
            per_epoch = elapsed / epoch
            progress(stats, per_epoch * min(cfg.epochs - epoch, cfg.patience - bad))
        if bad >= cfg.patience:
            result.stopped_early = True
            break
        if cfg.max_train_seconds is not None and elapsed > cfg.max_train_seconds:
            break
    if not np.isfinite(best_loss):
        raise FitFailed("no epoch gave a finite validation loss: the model learned nothing")
    result.train_seconds = time.perf_counter() - t_start - hook_seconds
    model.load_state_dict(best_state)
    model.eval()
    return result


def _param_groups(model: nn.Module, cfg: ModelConfig) -> list[dict[str, Any]]:
    """Weight decay on the black-box parts only, unless cfg.decay_physics."""
    physical = ("f_a.", "f_b.", "gain_logits", "mass_logits")
    decay: list[nn.Parameter] = []
    keep: list[nn.Parameter] = []
    for name, p in model.named_parameters():
        is_phys = cfg.structure and name.startswith(physical)
        (keep if is_phys and not cfg.decay_physics else decay).append(p)
    return [
        {"params": decay, "weight_decay": cfg.weight_decay},
        {"params": keep, "weight_decay": 0.0},
    ]


def _state(model: nn.Module) -> dict[str, Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def format_progress(stats: EpochStats, eta_s: float, max_epochs: int) -> str:
    """One terminal/log line per epoch."""
    mark = " *" if stats.best else ""
    return (
        f"epoch {stats.epoch:3d}/{max_epochs} train {stats.train_loss:.5f} val {stats.val_loss:.5f} "
        f"val_mae {stats.val_mae_c:.3f} C  {stats.seconds:.2f}s  eta <= {eta_s:.0f}s{mark}"
    )

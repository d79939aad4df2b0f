"""The residuals as an operator looks at them: the daily one-day-ahead MAE and its ratio to
the validation MAE against the drift threshold, with the drift streak and the suggested
boundary marked (the numbers are `deploy/drift.py`'s)."""

from __future__ import annotations

import pandas as pd

from pipeline import plots
from pipeline.deploy.drift import Residuals


def residuals_png(rep: Residuals) -> bytes:
    fig, ax = plots.figure(10, 2.6, rows=2)
    top, bottom = ax[0, 0], ax[1, 0]
    if not rep.daily:
        top.text(
            0.5, 0.5, "no day after the training span yet", ha="center", transform=top.transAxes
        )
        return plots.png_bytes(fig)
    days = pd.DataFrame(rep.daily)
    x = pd.to_datetime(days["date"])
    top.plot(x, days["mae_c"], marker="o", ms=3, color="tab:blue", label="daily MAE")
    top.axhline(
        rep.val_mae_c, color="k", lw=0.8, ls=":", label=f"validation {rep.val_mae_c:.3f} °C"
    )
    top.set_ylabel("one-day-ahead MAE [°C]")
    top.legend(fontsize=7)
    over = days["ratio"] > rep.threshold_ratio
    bottom.bar(x, days["ratio"], color=["tab:red" if o else "tab:gray" for o in over], width=0.8)
    bottom.axhline(
        rep.threshold_ratio,
        color="tab:red",
        lw=0.8,
        ls="--",
        label=f"threshold {rep.threshold_ratio:g}×",
    )
    if rep.suggested_boundary:
        b = pd.Timestamp(rep.suggested_boundary)
        for a in (top, bottom):
            a.axvline(b, color="tab:purple", lw=1.0)
        bottom.text(b, rep.threshold_ratio, f" boundary {rep.suggested_boundary}", fontsize=7)
    changepoint = rep.extra.get("changepoint_boundary")
    if changepoint and rep.suggested_boundary:  # beside the streak rule's day, once it has one
        c = pd.Timestamp(changepoint)
        top.axvline(c, color="tab:green", lw=1.0, ls=":", label=f"change point {changepoint}")
        top.legend(fontsize=7)
    bottom.set_ylabel("MAE / validation MAE")
    bottom.set_title(
        f"drift streak {rep.streak_days} of {rep.days_required} day(s) needed", fontsize=8
    )
    bottom.legend(fontsize=7)
    return plots.png_bytes(fig)

"""Plots of the clean 15-minute table."""

from __future__ import annotations

import pandas as pd

from pipeline import plots


def clean_overview_png(df: pd.DataFrame) -> bytes:
    """Zone and outdoor temperature, HVAC load, occupancy and gap flags over the whole span."""
    fig, ax = plots.figure(11, 2.1, rows=4)
    t = df["ts_utc"]
    ax[0, 0].plot(t, df["zone_temp_c"], lw=0.7, label="zone")
    ax[0, 0].plot(t, df["outdoor_temp_c"], lw=0.5, alpha=0.6, label="outdoor")
    ax[0, 0].set_ylabel("°C")
    ax[0, 0].legend(loc="upper right", fontsize=8)
    ax[1, 0].plot(t, df["hvac_load_w"] / 1000.0, lw=0.5, color="tab:red")
    ax[1, 0].set_ylabel("HVAC load kW")
    ax[2, 0].plot(t, df["occupancy"], lw=0.5, color="tab:green")
    ax[2, 0].set_ylabel("occupants")
    ax[3, 0].fill_between(t, df["gap_flag"], step="post", color="tab:gray")
    ax[3, 0].set_yticks([0, 1, 2], ["ok", "filled", "gap"])
    changes = df.index[df["regime"].ne(df["regime"].shift()) & (df.index > df.index[0])]
    for i in changes:
        for a in ax[:, 0]:
            a.axvline(t[i], color="k", ls="--", lw=1)
        ax[0, 0].annotate(
            str(df["regime"][i]), (t[i], ax[0, 0].get_ylim()[1]), fontsize=8, va="top"
        )
    ax[0, 0].set_title("clean_15min")
    return plots.png_bytes(fig)

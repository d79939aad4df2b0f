"""Timeline plot of the training windows: regimes, gaps and the train/val/test spans."""

from __future__ import annotations

import pandas as pd

from pipeline import plots
from pipeline.modnn.windows import Spans

SPAN_COLORS = {"train": "tab:blue", "val": "tab:orange", "test": "tab:green"}


def timeline_png(clean: pd.DataFrame, spans: Spans) -> bytes:
    fig, ax = plots.figure(11, 3.2)
    a = ax[0, 0]
    t = pd.to_datetime(clean["ts_utc"], utc=True)
    a.plot(t, clean["zone_temp_c"], lw=0.5, color="k", label="zone temperature")
    lo, hi = a.get_ylim()
    for s in (spans.train, spans.val, spans.test):
        a.axvspan(
            s.start_ts,
            s.stop_ts,
            color=SPAN_COLORS[s.name],
            alpha=0.2,
            label=f"{s.name} ({s.days:.1f} d)",
        )
    gaps = clean["gap_flag"].to_numpy() == 2
    if gaps.any():
        a.fill_between(
            t, lo, hi, where=gaps, color="tab:red", alpha=0.3, step="mid", label="long gap"
        )
    changes = clean.index[
        clean["regime"].ne(clean["regime"].shift()) & (clean.index > clean.index[0])
    ]
    for i in changes:
        a.axvline(t[i], color="tab:red", ls="--", lw=1.2)
        a.annotate(f" {clean['regime'][i]}", (t[i], hi), va="top", fontsize=8, color="tab:red")
    a.set_ylim(lo, hi)
    a.set_ylabel("°C")
    a.legend(loc="lower left", fontsize=7, ncol=5)
    a.set_title("regime_windows: spans of the current regime")
    return plots.png_bytes(fig)

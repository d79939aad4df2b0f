"""The fleet view: one row per site (coverage, accuracy, physics, control, registry, drift) and
the plots an operator scans first."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from pipeline import plots

COLUMNS = [
    "site",
    "clean_rows",
    "measured_share",
    "mae_c",
    "trv_ch",
    "wrong_sign_fraction",
    "saving_fraction",
    "agent_electric_kwh",
    "baseline_electric_kwh",
    "coil_saving_fraction",
    "prior_rules_saving_fraction",
    "agent_violation_ch_per_day",
    "baseline_violation_ch_per_day",
    "controller_candidate",
    "controller_production",
    "pimodnn_production",
    "last_retrain_utc",
    "drift",
]


@dataclass
class SiteResults:
    """What one site's partition last handed on (None where it has not got that far)."""

    site: str
    coverage: dict[str, Any] | None = None
    report: dict[str, Any] | None = None
    evaluation: dict[str, Any] | None = None
    residuals: dict[str, Any] | None = None
    controller_aliases: dict[str, str | None] = field(default_factory=dict)
    pimodnn_aliases: dict[str, str | None] = field(default_factory=dict)
    last_retrain_utc: str | None = None


def drift_state(residuals: dict[str, Any] | None) -> str:
    if not residuals:
        return "no residuals"
    ratio, streak = residuals.get("last_ratio"), residuals.get("streak_days", 0)
    need, limit = residuals.get("days_required", 0), residuals.get("threshold_ratio")
    if ratio is None:
        return "no day after training"
    word = "DRIFT" if need and streak >= need else "ok"
    return f"{word}: ratio {ratio:.2f} (limit {limit}), {streak}/{need} days above"


def _get(d: dict[str, Any] | None, key: str) -> Any:
    return None if d is None else d.get(key)


def fleet_table(sites: list[SiteResults]) -> pd.DataFrame:
    rows = []
    for s in sorted(sites, key=lambda x: x.site):
        rows.append(
            {
                "site": s.site,
                "clean_rows": _get(s.coverage, "clean_rows"),
                "measured_share": _get(s.coverage, "measured_share"),
                "mae_c": _get(s.report, "mae_c"),
                "trv_ch": _get(s.report, "trv_ch"),
                "wrong_sign_fraction": _get(s.report, "wrong_sign_fraction"),
                "saving_fraction": _get(s.evaluation, "saving_fraction"),
                "agent_electric_kwh": _get(s.evaluation, "agent_electric_kwh"),
                "baseline_electric_kwh": _get(s.evaluation, "baseline_electric_kwh"),
                "coil_saving_fraction": _get(s.evaluation, "coil_saving_fraction"),
                "prior_rules_saving_fraction": _get(s.evaluation, "prior_rules_saving_fraction"),
                "agent_violation_ch_per_day": _get(s.evaluation, "agent_violation_ch_per_day"),
                "baseline_violation_ch_per_day": _get(
                    s.evaluation, "baseline_violation_ch_per_day"
                ),
                "controller_candidate": s.controller_aliases.get("candidate"),
                "controller_production": s.controller_aliases.get("production"),
                "pimodnn_production": s.pimodnn_aliases.get("production"),
                "last_retrain_utc": s.last_retrain_utc,
                "drift": drift_state(s.residuals),
            }
        )
    return pd.DataFrame(rows, columns=COLUMNS)


def fleet_png(table: pd.DataFrame) -> bytes:
    """Coverage, MAE, saving and violation per site, one panel each."""
    plt = plots.pyplot()
    panels = [
        ("measured_share", "measured share of 15-min steps", None),
        ("mae_c", "test MAE [degC]", None),
        ("saving_fraction", "electric saving vs G36 + economizer", 0.0),
        ("agent_violation_ch_per_day", "agent violation [degC h/day]", None),
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.2))
    x = np.arange(len(table))
    for ax, (col, title, ref) in zip(axes, panels, strict=True):
        values = pd.to_numeric(table[col], errors="coerce").to_numpy(dtype=float)
        ax.bar(x, np.nan_to_num(values), color="tab:blue")
        for i, v in enumerate(values):
            ax.text(
                i, 0, "n/a" if np.isnan(v) else f"{v:.3g}", ha="center", va="bottom", fontsize=7
            )
        if ref is not None:
            ax.axhline(ref, color="k", lw=0.8)
        ax.set_xticks(x, table["site"], rotation=30, ha="right", fontsize=7)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return plots.png_bytes(fig)

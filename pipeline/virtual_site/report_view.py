"""How a site report reads: a Markdown table per month, the terminal's text, a plot of zone
temperature against its bounds. The figures themselves are computed in `report.py`."""

from __future__ import annotations

from typing import Any

import pandas as pd

from pipeline.constants import STEPS_PER_DAY


def report_markdown(report: dict[str, Any]) -> str:
    keys = [
        ("comfort_violation_ch_per_day", "comfort violation [degC h/day]"),
        ("within_bounds_pct", "time within bounds [%]"),
        ("coil_energy_kwh", "coil energy [kWh]"),
        ("coil_heating_kwh", "  heating [kWh]"),
        ("coil_cooling_kwh", "  cooling [kWh]"),
        ("peak_coil_load_kw", "peak coil load [kW]"),
    ]
    head = "| month | days | " + " | ".join(label for _, label in keys) + " |"
    rule = "|" + "---|" * (len(keys) + 2)
    rows = [
        f"| {m['month']} | {m['days']:g} | " + " | ".join(f"{m[k]:g}" for k, _ in keys) + " |"
        for m in report["months"]
    ]
    total = f"| **all** | {report['days']:g} | " + " | ".join(f"**{report[k]:g}**" for k, _ in keys)
    return "\n".join([head, rule, *rows, total + " |"])


def format_report(report: dict[str, Any]) -> str:
    """Plain-text report for the terminal."""
    lines = [
        f"span: {report['days']:g} days",
        f"comfort violation: {report['comfort_violation_ch_per_day']:.3f} degC*h/day "
        f"(occupied {report['comfort_violation_occupied_ch_per_day']:.3f})",
        f"time within comfort bounds: {report['within_bounds_pct']:.1f} % "
        f"(occupied {report['within_bounds_occupied_pct']:.1f} %)",
        f"coil energy: {report['coil_energy_kwh']:.1f} kWh "
        f"(heating {report['coil_heating_kwh']:.1f}, cooling {report['coil_cooling_kwh']:.1f})",
        f"peak coil load: {report['peak_coil_load_kw']:.2f} kW",
        "per month:",
    ]
    for m in report["months"]:
        lines.append(
            f"  {m['month']}: {m['comfort_violation_ch_per_day']:.3f} degC*h/day, "
            f"{m['within_bounds_pct']:.1f} % within, {m['coil_energy_kwh']:.1f} kWh, "
            f"peak {m['peak_coil_load_kw']:.2f} kW"
        )
    return "\n".join(lines)


def zone_temperature_png(truth: pd.DataFrame, max_days: int = 14) -> bytes:
    """PNG of zone temperature against its bounds over the last `max_days` days."""
    from pipeline import plots

    part = truth.tail(max_days * STEPS_PER_DAY)
    x = pd.to_datetime(part["local_time"].map(lambda t: t.replace(tzinfo=None)))
    fig, ax = plots.figure(10, 3.2)
    ax = ax[0, 0]
    ax.fill_between(x, part["low_c"], part["high_c"], step="post", alpha=0.2, label="bounds")
    ax.plot(x, part["zone_temp_c"], lw=1.0, label="zone")
    ax.plot(x, part["outdoor_temp_c"], lw=0.6, alpha=0.6, label="outdoor")
    ax.set_ylabel("degC")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.autofmt_xdate()
    return plots.png_bytes(fig, dpi=100)

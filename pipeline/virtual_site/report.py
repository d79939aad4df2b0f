"""The operating report of a simulated span: comfort, coil energy, electricity, cost, peaks.

Computed from the simulator's ground truth (15-minute rows from `run_closed_loop`), for the
whole span and per calendar month (local time).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from pipeline.constants import STEP_HOURS, STEPS_PER_DAY
from pipeline.hvac.energy import Plant, electric_power_w, fan_power_w, price_per_kwh
from pipeline.site.config import TariffSettings


def _summary(
    df: pd.DataFrame, plant: Plant | None = None, tariff: TariffSettings | None = None
) -> dict[str, Any]:
    plant, tariff = plant or Plant(), tariff or TariffSettings()
    t = df["zone_temp_c"].to_numpy()
    low, high = df["low_c"].to_numpy(), df["high_c"].to_numpy()
    violation = np.maximum(low - t, 0.0) + np.maximum(t - high, 0.0)  # degC outside bounds
    occupied = df["occupied"].to_numpy(dtype=bool)
    coil = df["coil_load_w"].to_numpy()
    q_sup = df["supply_airflow_m3s"].to_numpy()
    days = len(df) * STEP_HOURS / 24.0
    heating_kwh = float(np.clip(coil, 0, None).sum() * STEP_HOURS / 1000.0)
    cooling_kwh = float(-np.clip(coil, None, 0).sum() * STEP_HOURS / 1000.0)
    fan_hours = float((q_sup > 0).sum() * STEP_HOURS)
    fan_kwh = float(fan_power_w(q_sup, plant).sum() * STEP_HOURS / 1000.0)
    electric_w = electric_power_w(coil, q_sup, plant)
    electric_kwh_step = electric_w * STEP_HOURS / 1000.0
    local = list(df["local_time"])
    energy_cost = float((electric_kwh_step * price_per_kwh(local, tariff)).sum())
    # the demand charge: each calendar month's highest 15-minute demand in the span
    month = np.array([t.year * 100 + t.month for t in local])
    peaks = [float(electric_w[month == m].max()) / 1000.0 for m in np.unique(month)]
    demand_cost = float(sum(peaks) * tariff.demand_charge_per_kw)
    electric_kwh = float(electric_kwh_step.sum())
    tdis = float(violation.sum() * STEP_HOURS)
    return {
        "days": round(days, 2),
        "comfort_violation_ch_per_day": round(tdis / days, 4),
        "comfort_violation_occupied_ch_per_day": round(
            float(violation[occupied].sum() * STEP_HOURS / days), 4
        ),
        "discomfort_kh": round(tdis, 3),
        "within_bounds_pct": round(float((violation <= 0.0).mean() * 100.0), 2),
        "within_bounds_occupied_pct": round(
            float((violation[occupied] <= 0.0).mean() * 100.0) if occupied.any() else 100.0, 2
        ),
        "max_violation_c": round(float(violation.max()), 3),
        "coil_energy_kwh": round(heating_kwh + cooling_kwh, 2),
        "coil_heating_kwh": round(heating_kwh, 2),
        "coil_cooling_kwh": round(cooling_kwh, 2),
        "peak_coil_load_kw": round(float(np.abs(coil).max() / 1000.0), 3),
        "fan_hours": round(fan_hours, 1),
        "fan_energy_kwh": round(fan_kwh, 2),
        "electric_kwh": round(electric_kwh, 2),
        "peak_electric_kw": round(float(electric_w.max()) / 1000.0, 3),
        "energy_cost": round(energy_cost, 2),
        "demand_cost": round(demand_cost, 2),
        "cost": round(energy_cost + demand_cost, 2),
        "co2_kg": round(electric_kwh * tariff.co2_kg_per_kwh, 2),
        "mean_zone_temp_c": round(float(t.mean()), 2),
        "mean_outdoor_temp_c": round(float(df["outdoor_temp_c"].mean()), 2),
    }


def site_report(
    truth: pd.DataFrame, plant: Plant | None = None, tariff: TariffSettings | None = None
) -> dict[str, Any]:
    """Whole-span figures plus one entry per calendar month (local time). Electricity, cost
    and emissions with the given plant and tariff (default: the reference office's)."""
    report = _summary(truth, plant, tariff)
    month = truth["local_time"].map(lambda t: f"{t.year:04d}-{t.month:02d}")
    report["months"] = [
        {"month": m, **_summary(part, plant, tariff)}
        for m, part in truth.groupby(month.to_numpy(), sort=True)
    ]
    return report


def simulated_days(truth: pd.DataFrame) -> np.ndarray:
    """The date of each row's simulated day: blocks of STEPS_PER_DAY rows from the start, dated
    by their first row. EnergyPlus runs on standard time, so in summer a simulated day runs from
    01:00 to 00:45 daylight time and calendar dates would split it in two."""
    first = truth["local_time"].iloc[::STEPS_PER_DAY].map(lambda t: t.date().isoformat())
    return np.repeat(first.to_numpy(), STEPS_PER_DAY)[: len(truth)]


def daily_report(
    truth: pd.DataFrame, plant: Plant | None = None, tariff: TariffSettings | None = None
) -> list[dict[str, Any]]:
    """The same figures per simulated day."""
    day = simulated_days(truth)
    return [
        {"date": d, **_summary(part, plant, tariff)} for d, part in truth.groupby(day, sort=True)
    ]

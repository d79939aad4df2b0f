"""The closed-loop KPIs against numbers worked out by hand: a two-day trace whose violation,
coil, fan, electric, cost, peak and emission figures are computed in this file from their
definitions (DESIGN.md's formulas, `[plant]` and `[tariff]` defaults), not read back from
the code under test."""

from __future__ import annotations

import datetime as dt
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd
import pytest

from pipeline.control.closed_loop import _saving
from pipeline.control.evaluation import comfort_limit
from pipeline.site.config import load_site
from pipeline.virtual_site.report import daily_report, site_report
from tests.control_fixtures import SITE_FILE

STEP_H = 0.25
TZ = ZoneInfo("America/New_York")
START = dt.datetime(2025, 7, 14, tzinfo=TZ)  # a Monday in July: the peak season


def trace() -> pd.DataFrame:
    n = 192
    t = [START + dt.timedelta(minutes=15 * i) for i in range(n)]
    zone = np.full(n, 22.0)
    zone[40:44] = 25.0  # Mon 10:00-10:45, occupied: 1 K above the 24 degC bound, 4 steps
    zone[100] = 19.5  # Tue 01:00, unoccupied: 1.5 K below the 21 degC bound, 1 step
    occupied = np.zeros(n, dtype=bool)
    occupied[28:76] = occupied[124:172] = True  # 07:00-19:00 both days
    coil = np.zeros(n)
    coil[0:8] = 2000.0  # Mon 00:00-01:45 heating (off-peak)
    coil[52:64] = -3000.0  # Mon 13:00-15:45 cooling (peak window 12-18 on a weekday)
    q = np.zeros(n)
    q[52:72] = 0.28  # the fan's design airflow: 250 W
    q[100:140] = 0.14  # half of it: 250/8 W (cube law)
    return pd.DataFrame(
        {
            "local_time": t,
            "zone_temp_c": zone,
            "low_c": 21.0,
            "high_c": 24.0,
            "occupied": occupied,
            "coil_load_w": coil,
            "supply_airflow_m3s": q,
            "outdoor_temp_c": 30.0,
        }
    )


# worked out from the trace above
HEAT_KWH = 2000 * 8 * STEP_H / 1000  # 4.0
COOL_KWH = 3000 * 12 * STEP_H / 1000  # 9.0
FAN_KWH = (20 * 250 + 40 * 250 / 8) * STEP_H / 1000  # 1.5625
ELECTRIC_KWH = HEAT_KWH / 3 + COOL_KWH / 3 + FAN_KWH  # COPs 3 and 3
VIOLATION_CH = 4 * 1.0 * STEP_H + 1 * 1.5 * STEP_H  # 1.375 degC*h in 2 days
PEAK_KW = (3000 / 3 + 250) / 1000  # the cooling steps with the fan at design airflow
ENERGY_COST = (
    (HEAT_KWH / 3) * 0.12  # night heating, off-peak
    + 12 * (1000 + 250) * STEP_H / 1000 * 0.20  # cooling and fan, 13:00-15:45, on-peak
    + 8 * 250 * STEP_H / 1000 * 0.20  # fan alone 16:00-17:45, on-peak
    + 40 * (250 / 8) * STEP_H / 1000 * 0.12  # Tue 01:00-10:45 at half airflow, off-peak
)
DEMAND_COST = PEAK_KW * 15.0  # one month, one peak, 15 per kW


def test_the_span_kpis_are_the_hand_computed_ones() -> None:
    r = site_report(trace())
    assert r["days"] == 2.0
    assert r["discomfort_kh"] == pytest.approx(VIOLATION_CH, abs=1e-3)
    assert r["comfort_violation_ch_per_day"] == pytest.approx(VIOLATION_CH / 2, abs=1e-4)
    assert r["comfort_violation_occupied_ch_per_day"] == pytest.approx(1.0 / 2, abs=1e-4)
    assert r["max_violation_c"] == pytest.approx(1.5)
    assert r["within_bounds_pct"] == pytest.approx(100 * 187 / 192, abs=0.01)
    assert r["within_bounds_occupied_pct"] == pytest.approx(100 * 92 / 96, abs=0.01)
    assert r["coil_heating_kwh"] == pytest.approx(HEAT_KWH, abs=0.01)
    assert r["coil_cooling_kwh"] == pytest.approx(COOL_KWH, abs=0.01)
    assert r["coil_energy_kwh"] == pytest.approx(HEAT_KWH + COOL_KWH, abs=0.01)
    assert r["peak_coil_load_kw"] == pytest.approx(3.0)
    assert r["fan_hours"] == pytest.approx(60 * STEP_H)
    assert r["fan_energy_kwh"] == pytest.approx(FAN_KWH, abs=0.005)
    assert r["electric_kwh"] == pytest.approx(ELECTRIC_KWH, abs=0.005)
    assert r["peak_electric_kw"] == pytest.approx(PEAK_KW, abs=1e-3)
    assert r["energy_cost"] == pytest.approx(ENERGY_COST, abs=0.006)
    assert r["demand_cost"] == pytest.approx(DEMAND_COST, abs=0.006)
    assert r["cost"] == pytest.approx(ENERGY_COST + DEMAND_COST, abs=0.006)
    assert r["co2_kg"] == pytest.approx(ELECTRIC_KWH * 0.4, abs=0.005)
    assert r["mean_zone_temp_c"] == pytest.approx(
        (190 * 22 + 4 * 25 + 19.5 - 5 * 22) / 190 + 0, abs=0.1
    )
    assert [m["month"] for m in r["months"]] == ["2025-07"]


def test_each_day_carries_its_own_share() -> None:
    days = daily_report(trace())
    assert [d["date"] for d in days] == ["2025-07-14", "2025-07-15"]
    assert days[0]["comfort_violation_ch_per_day"] == pytest.approx(1.0)
    assert days[1]["comfort_violation_ch_per_day"] == pytest.approx(0.375)
    assert days[0]["coil_energy_kwh"] == pytest.approx(13.0, abs=0.01)
    assert days[1]["coil_energy_kwh"] == 0.0
    assert days[1]["fan_energy_kwh"] == pytest.approx(40 * 250 / 8 * STEP_H / 1000, abs=0.005)
    total = sum(d["electric_kwh"] for d in days)
    assert total == pytest.approx(ELECTRIC_KWH, abs=0.01)


def test_the_demand_charge_takes_each_months_own_peak() -> None:
    df = trace()
    later = df.copy()  # the same two days a month later, at twice the cooling load
    later["local_time"] = [t + dt.timedelta(days=31) for t in df["local_time"]]
    later["coil_load_w"] = df["coil_load_w"] * 2
    r = site_report(pd.concat([df, later], ignore_index=True))
    august_peak = (6000 / 3 + 250) / 1000
    assert r["demand_cost"] == pytest.approx((PEAK_KW + august_peak) * 15.0, abs=0.006)
    assert r["peak_electric_kw"] == pytest.approx(august_peak, abs=1e-3)


@pytest.mark.parametrize(
    ("agent", "baseline", "saving"),
    [(77.1, 87.4, 0.1178), (87.4, 87.4, 0.0), (104.8, 87.4, -0.1991), (0.0, 50.0, 1.0)],
)
def test_saving_fraction_is_one_minus_agent_over_baseline(agent, baseline, saving) -> None:
    assert _saving(agent, baseline) == pytest.approx(saving, abs=1e-4)


@pytest.mark.parametrize(("baseline", "site_limit", "limit"), [(0.03, 0.10, 0.10), (0.2, 0.1, 0.2)])
def test_the_comfort_limit_is_the_larger_of_baseline_and_site(baseline, site_limit, limit) -> None:
    site = load_site(SITE_FILE)
    site = site.model_copy(
        update={"control": site.control.model_copy(update={"max_violation_ch_per_day": site_limit})}
    )
    assert comfort_limit({"baseline_violation_ch_per_day": baseline}, site) == limit

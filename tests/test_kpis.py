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


def test_every_figure_is_rounded_to_what_it_means() -> None:
    """The report's figures, exactly as shown: kWh and cost to 0.01, kW to 0.001, hours to
    0.1, violation per day to 0.0001 (a changed rounding is a changed report)."""
    r = site_report(trace())
    assert r["electric_kwh"] == round(ELECTRIC_KWH, 2) == 5.9
    assert r["fan_energy_kwh"] == round(FAN_KWH, 2) == 1.56
    assert r["coil_heating_kwh"] == 4.0 and r["coil_cooling_kwh"] == 9.0
    assert r["coil_energy_kwh"] == 13.0
    assert r["co2_kg"] == round(ELECTRIC_KWH * 0.4, 2) == 2.36
    assert r["energy_cost"] == round(ENERGY_COST, 2)
    assert r["demand_cost"] == round(DEMAND_COST, 2) == 18.75
    assert r["cost"] == round(ENERGY_COST + DEMAND_COST, 2)
    assert r["peak_electric_kw"] == 1.25 and r["peak_coil_load_kw"] == 3.0
    assert r["comfort_violation_ch_per_day"] == 0.6875 and r["discomfort_kh"] == 1.375
    assert r["comfort_violation_occupied_ch_per_day"] == 0.5
    assert r["max_violation_c"] == 1.5 and r["fan_hours"] == 15.0
    assert r["within_bounds_pct"] == round(100 * 187 / 192, 2) == 97.4
    assert r["within_bounds_occupied_pct"] == round(100 * 92 / 96, 2) == 95.83
    assert r["mean_zone_temp_c"] == round((187 * 22 + 4 * 25 + 19.5) / 192, 2) == 22.05
    assert r["mean_outdoor_temp_c"] == 30.0


def test_large_figures_show_the_unit_conversions() -> None:
    """A 100 kW coil for 2 days and a fan at 1.5 x design: per-mille errors in a kWh or kW
    conversion show at these magnitudes."""
    df = trace()
    df["coil_load_w"] = np.where(np.arange(len(df)) < 96, 100_000.0, -50_000.0)
    df["supply_airflow_m3s"] = 0.42  # 1.5 x the design airflow: 250 * 3.375 W
    df["zone_temp_c"] = 22.3456
    r = site_report(df)
    assert r["coil_heating_kwh"] == 2400.0 and r["coil_cooling_kwh"] == 1200.0
    assert r["fan_energy_kwh"] == round(250 * 1.5**3 * 48 / 1000, 2) == 40.5
    assert r["electric_kwh"] == round(2400 / 3 + 1200 / 3 + 40.5, 2) == 1240.5
    assert r["peak_coil_load_kw"] == 100.0
    assert r["peak_electric_kw"] == round((100_000 / 3 + 250 * 1.5**3) / 1000, 3) == 34.177
    assert r["mean_zone_temp_c"] == 22.35
    assert r["days"] == 2.0 and site_report(df.iloc[:184])["days"] == 1.92


def test_an_unoccupied_span_is_all_within_bounds_while_occupied() -> None:
    df = trace()
    df["occupied"] = False
    assert site_report(df)["within_bounds_occupied_pct"] == 100.0
    assert site_report(df)["comfort_violation_occupied_ch_per_day"] == 0.0


def test_an_occupied_column_of_0_and_1_counts_as_flags() -> None:
    df = trace()
    df["occupied"] = df["occupied"].astype(int)
    assert site_report(df)["comfort_violation_occupied_ch_per_day"] == 0.5


def test_months_and_days_come_in_date_order_with_the_sites_plant_and_tariff() -> None:
    """Whatever the row order of the blocks, months and days are listed by date; and each
    month and day is counted with the plant and tariff given, not the defaults."""
    from pipeline.hvac.energy import Plant
    from pipeline.site.config import TariffSettings

    df = trace()
    later = df.copy()
    later["local_time"] = [t + dt.timedelta(days=31) for t in df["local_time"]]
    both = pd.concat([later, df], ignore_index=True)  # August first
    plant = Plant(cop_heating=2.0, cop_cooling=4.0)
    tariff = TariffSettings(
        energy_price_per_kwh=1.0, peak_price_per_kwh=1.0, demand_charge_per_kw=0.0
    )
    r = site_report(both, plant, tariff)
    assert [m["month"] for m in r["months"]] == ["2025-07", "2025-08"]
    per_month = HEAT_KWH / 2 + COOL_KWH / 4 + FAN_KWH
    assert [m["electric_kwh"] for m in r["months"]] == [round(per_month, 2)] * 2
    assert [m["cost"] for m in r["months"]] == [round(per_month, 2)] * 2
    assert r["electric_kwh"] == round(2 * per_month, 2)
    assert r["cost"] == round(2 * per_month, 2)  # the span's cost with the tariff given too
    days = daily_report(both, plant, tariff)
    assert [d["date"] for d in days] == ["2025-07-14", "2025-07-15", "2025-08-14", "2025-08-15"]
    assert days[0]["electric_kwh"] == round(
        HEAT_KWH / 2 + COOL_KWH / 4 + 20 * 250 * STEP_H / 1000, 2
    )
    assert days[0]["cost"] == days[0]["electric_kwh"]


def test_awkward_numbers_round_to_their_stated_digits() -> None:
    """Figures with more digits than are shown, so each rounding is seen: violation per day to
    4 digits, K*h and degC to 3, kWh to 2, kW to 3, hours to 1."""
    df = trace()
    df.loc[40:43, "zone_temp_c"] = 24.123456  # 0.123456 K over, 4 steps
    df.loc[100, "zone_temp_c"] = 19.87654  # 1.12346 K under, 1 step
    df["coil_load_w"] = 0.0
    df.loc[0:6, "coil_load_w"] = 2345.678  # 7 steps
    df.loc[50:54, "coil_load_w"] = -3456.789  # 5 steps
    df["supply_airflow_m3s"] = 0.0
    df.loc[50:110, "supply_airflow_m3s"] = 0.28  # 61 steps: 15.25 h
    df["outdoor_temp_c"] = 30.12345
    r = site_report(df)
    tdis = (4 * 0.123456 + 1.12346) * STEP_H
    assert r["discomfort_kh"] == round(tdis, 3)
    assert r["comfort_violation_ch_per_day"] == round(tdis / 2, 4)
    assert r["comfort_violation_occupied_ch_per_day"] == round(4 * 0.123456 * STEP_H / 2, 4)
    assert r["max_violation_c"] == round(1.12346, 3)
    heat, cool = 2345.678 * 7 * STEP_H / 1000, 3456.789 * 5 * STEP_H / 1000
    assert r["coil_heating_kwh"] == round(heat, 2) and r["coil_cooling_kwh"] == round(cool, 2)
    assert r["coil_energy_kwh"] == round(heat + cool, 2)
    assert r["peak_coil_load_kw"] == round(3.456789, 3)
    assert r["fan_hours"] == round(15.25, 1)
    peak_kw = (3456.789 / 3 + 250) / 1000
    assert r["demand_cost"] == round(peak_kw * 15.0, 2)
    assert r["mean_outdoor_temp_c"] == 30.12
    assert r["cost"] == round(r["energy_cost"] + peak_kw * 15.0, 2)


def test_term_scales_are_the_mean_absolute_weighted_terms() -> None:
    from pipeline.control.reward import TERMS, RewardTerms, term_scales

    a = np.array([-1.0, 3.0, np.nan])  # a gap (NaN) is left out of the mean
    terms = RewardTerms(**{t: a * (k + 1) for k, t in enumerate(TERMS)})
    assert term_scales(terms) == {t: 2.0 * (k + 1) for k, t in enumerate(TERMS)}


@pytest.mark.parametrize(
    ("local", "peak"),
    [
        ("2025-07-14 12:00", True),  # the window's first step (start <= hour)
        ("2025-07-14 11:45", False),
        ("2025-07-14 12:15", True),  # hour = 12.25, not 11.75
        ("2025-07-14 17:45", True),
        ("2025-07-14 18:00", False),  # the end is not in the window (hour < end)
        ("2025-07-18 13:00", True),  # Friday
        ("2025-07-19 13:00", False),  # Saturday: weekdays only
        ("2025-07-20 13:00", False),  # Sunday
        ("2025-10-14 13:00", False),  # October: not a peak month
    ],
)
def test_the_peak_window_by_hour_weekday_and_month(local: str, peak: bool) -> None:
    from pipeline.hvac.energy import price_per_kwh
    from pipeline.site.config import TariffSettings

    t = pd.Timestamp(local, tz="America/New_York").to_pydatetime()
    price = price_per_kwh([t], TariffSettings())[0]
    assert price == (0.20 if peak else 0.12)
    every_day = TariffSettings(peak_weekdays_only=False)
    weekend = t.weekday() >= 5 and t.month == 7
    assert price_per_kwh([t], every_day)[0] == (0.20 if peak or weekend else 0.12)


def test_a_peak_window_on_a_quarter_hour_uses_the_minutes() -> None:
    from pipeline.hvac.energy import price_per_kwh
    from pipeline.site.config import TariffSettings

    tariff = TariffSettings(peak_start_hour=12.25)
    at = [
        pd.Timestamp(f"2025-07-14 {hm}", tz="America/New_York").to_pydatetime()
        for hm in ("12:00", "12:15")
    ]
    assert price_per_kwh(at, tariff).tolist() == [0.12, 0.20]


def test_the_air_side_of_one_action() -> None:
    """Mixed air, coil load and zone load of one AHU action, from their definitions."""
    from pipeline.constants import RHO_CP
    from pipeline.hvac.ahu import AhuAction, air_side

    state = air_side(AhuAction(0.2, 0.05, 14.0), zone_temp_c=24.0, outdoor_temp_c=32.0)
    mix = 0.25 * 32.0 + 0.75 * 24.0  # 26 degC: a quarter outdoor air
    assert state.mixed_temp_c == pytest.approx(mix)
    assert state.coil_load_w == pytest.approx(RHO_CP * 0.2 * (14.0 - mix))
    assert state.zone_load_w == pytest.approx(RHO_CP * 0.2 * (14.0 - 24.0))
    off = air_side(AhuAction(0.0, 0.0, 14.0), zone_temp_c=24.0, outdoor_temp_c=32.0)
    assert off.coil_load_w == 0.0 and off.zone_load_w == 0.0 and off.mixed_temp_c == 24.0


def test_clip_action_holds_the_bounds_and_the_minimum_outdoor_air_only_when_asked() -> None:
    from pipeline.hvac.ahu import AhuAction, clip_action
    from pipeline.site.config import Actuators

    lim = Actuators()
    wild = AhuAction(5.0, 0.0, 50.0)
    occupied = clip_action(wild, lim, occupied=True)
    assert occupied == AhuAction(lim.supply_airflow_max_m3s, 0.0, lim.supply_temp_max_c)
    with_oa = clip_action(wild, lim, occupied=True, min_outdoor_air=True)
    assert with_oa.outdoor_airflow_m3s == lim.min_outdoor_airflow_m3s
    night = clip_action(AhuAction(0.0, 0.0, 0.0), lim, occupied=False, min_outdoor_air=True)
    assert night == AhuAction(0.0, 0.0, lim.supply_temp_min_c)  # no minimum at night
    day = clip_action(AhuAction(0.0, 0.0, 0.0), lim, occupied=True)
    assert day.supply_airflow_m3s == lim.supply_airflow_min_occupied_m3s


def test_the_plant_resolves_each_figure_and_scales_the_fan_to_the_design_airflow() -> None:
    from pipeline.hvac.energy import REFERENCE_FAN_W, Plant
    from pipeline.site.config import Actuators, PlantSettings

    big = Actuators(supply_airflow_max_m3s=0.56)
    p = Plant.of(PlantSettings(cop_heating=2.5, cop_cooling=3.5), big)
    assert (p.cop_heating, p.cop_cooling) == (2.5, 3.5)
    assert (p.fan_design_w, p.fan_design_m3s) == (pytest.approx(2 * REFERENCE_FAN_W), 0.56)
    given = Plant.of(PlantSettings(fan_design_w=300.0, fan_design_m3s=0.4), big)
    assert (given.fan_design_w, given.fan_design_m3s) == (300.0, 0.4)


def test_the_outdoor_fraction_is_held_to_0_1_and_is_0_with_the_fan_off() -> None:
    from pipeline.hvac.ahu import outdoor_fraction

    got = outdoor_fraction([0.0, 0.1, 0.1, 0.2], [0.05, -0.05, 0.15, 0.05])
    assert got.tolist() == [0.0, 0.0, 1.0, 0.25]


def test_the_coil_deadband_is_strictly_inside_its_band_and_the_flag_is_off_by_default() -> None:
    from pipeline.hvac.ahu import clip_arrays, coil_deadband
    from pipeline.site.config import Actuators

    # 1 K apart exactly: outside the band, the setpoint holds; 0.9 K: the mixed air
    assert coil_deadband([14.0, 14.1], [15.0, 15.0], 1.0).tolist() == [14.0, 15.0]
    lim = Actuators()
    q, q_out, _ = clip_arrays([0.2], [0.0], [14.0], lim, [True])  # no minimum unless asked
    assert (q[0], q_out[0]) == (0.2, 0.0)

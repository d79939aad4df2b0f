"""Run the virtual site in closed loop and write its BMS trend logs.

`run_closed_loop` is the testbed (any `Controller`), `simulate_site` the data generator
(baseline + excitation -> trend files + report).
"""

from __future__ import annotations

import datetime as dt
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import pandas as pd

from pipeline.constants import RHO_AIR, STEP_SECONDS
from pipeline.hvac.ahu import AhuAction, Controller, SiteObservation, air_side, clip_action
from pipeline.hvac.baseline import (
    BaselineSettings,
    Excitation,
    ExcitationSettings,
    Guideline36Baseline,
)
from pipeline.hvac.comfort import comfort_bounds, is_occupied, local_hour
from pipeline.paths import PROJECT_ROOT
from pipeline.site.config import Actuators, Comfort, SiteConfig, load_site
from pipeline.virtual_site.engine import ZoneEngine, ZoneInputs
from pipeline.virtual_site.gains import GainsConfig, OfficeGains
from pipeline.virtual_site.model_file import Building
from pipeline.virtual_site.report import site_report
from pipeline.virtual_site.trendlog import TrendLogSettings, write_trend_logs
from pipeline.virtual_site.weather import WeatherFile, resolve

SITE_FILE = PROJECT_ROOT / "sites" / "virtual_office.toml"
DEFAULT_START = dt.date(2025, 5, 1)
DEFAULT_REGIME_CHANGE = dt.date(2025, 7, 1)  # the `heat_lamps` regime of the site file
DEFAULT_DAYS = 120
# G36 minimum outdoor air for the office (ASHRAE 62.1: 2.5 L/s per person for 5 people
# + 0.3 L/s per m2 for 80 m2); the site file carries the same value
MIN_OUTDOOR_AIRFLOW_M3S = 0.0365


def default_limits() -> Actuators:
    return Actuators(min_outdoor_airflow_m3s=MIN_OUTDOOR_AIRFLOW_M3S)


def virtual_site() -> SiteConfig:
    """The site file of the virtual site: its comfort bounds and actuator limits rule here."""
    return load_site(SITE_FILE)


@dataclass
class SimulationResult:
    truth: pd.DataFrame  # 15-minute ground truth (the pipeline never sees it)
    files: list[Path]
    rows: int  # trend rows written
    report: dict[str, Any]
    weather: WeatherFile
    seconds: dict[str, float] = field(default_factory=dict)


def step_times(
    start: dt.date, n_steps: int, weather: WeatherFile
) -> tuple[pd.DatetimeIndex, pd.DatetimeIndex]:
    """UTC and local start times of each step. EnergyPlus runs on the weather file's
    standard-time clock from local midnight of `start`; daylight saving only moves schedules."""
    t0 = pd.Timestamp(start) - pd.Timedelta(hours=weather.utc_offset_h)
    utc = pd.date_range(t0, periods=n_steps, freq=f"{STEP_SECONDS}s", tz="UTC")
    return utc, utc.tz_convert(ZoneInfo(weather.timezone))


def observe(readings: Any, now: dt.datetime, people: int) -> SiteObservation:
    """What a controller sees at the start of a step: BMS-like points, solar clipped at 0."""
    return SiteObservation(
        local_time=now,
        zone_temp_c=readings.zone_temp_c,
        outdoor_temp_c=readings.outdoor_temp_c,
        solar_w_m2=max(readings.solar_w_m2, 0.0),
        occupancy=people,
    )


def zone_inputs(action: AhuAction, g: Any) -> ZoneInputs:
    return ZoneInputs(
        supply_mass_flow_kg_s=RHO_AIR * action.supply_airflow_m3s,
        supply_temp_c=action.supply_temp_c,
        people=g.people,
        occupant_plug_w=g.occupant_plug_w,
        heat_lamp_w=g.heat_lamp_w,
    )


def truth_row(
    ts_utc: pd.Timestamp,
    obs: SiteObservation,
    g: Any,
    action: AhuAction,
    after: Any,
    comfort: Comfort,
) -> dict[str, Any]:
    """One step of the ground truth (TRUTH_COLUMNS): the state at its start, the action held
    (already clipped), the air side it produced, and the zone after it."""
    hour = local_hour(obs.local_time)
    low, high = comfort_bounds(hour, comfort)
    return {
        "ts_utc": ts_utc,
        "local_time": obs.local_time,
        "zone_temp_c": obs.zone_temp_c,
        "zone_temp_next_c": after.zone_temp_c,
        "outdoor_temp_c": obs.outdoor_temp_c,
        "solar_w_m2": obs.solar_w_m2,
        "occupancy": g.people,
        "heat_lamp_w": g.heat_lamp_w,
        **asdict(action),
        **asdict(air_side(action, obs.zone_temp_c, obs.outdoor_temp_c)),
        "eplus_zone_load_w": after.hvac_sensible_w,
        "low_c": low,
        "high_c": high,
        "occupied": is_occupied(hour, comfort),
    }


def run_closed_loop(
    controller: Controller,
    *,
    start: dt.date = DEFAULT_START,
    days: int = 2,
    weather: str | WeatherFile | None = None,
    gains: OfficeGains | None = None,
    excitation: Excitation | None = None,
    comfort: Comfort | None = None,
    limits: Actuators | None = None,
    warmup_days: tuple[int, int] = (1, 3),
    building: Building | None = None,
) -> pd.DataFrame:
    """Step the site for `days` days under `controller`; one row per 15-minute step.

    Row k holds the state at the start of step k (zone temperature etc.), the action held
    during the step, and the air side it produced; `zone_temp_next_c` is the state after.
    `building` None is the reference office (80 m2); a fleet site passes its own
    (`fleet.FleetSite.building`).
    """
    w = weather if isinstance(weather, WeatherFile) else resolve(weather)
    gains = gains or OfficeGains(GainsConfig())
    comfort = comfort or Comfort()
    limits = limits or default_limits()
    rows: list[dict[str, Any]] = []
    with ZoneEngine(w, start, days, warmup_days=warmup_days, building=building) as engine:
        utc, local = step_times(start, engine.n_steps, w)
        readings = engine.reset()
        for k in range(engine.n_steps):
            now = local[k].to_pydatetime()
            g = gains.at(now)
            obs = observe(readings, now, g.people)
            hour = local_hour(now)
            occupied = is_occupied(hour, comfort)
            action = controller.act(obs)
            if excitation is not None:
                action = excitation.apply(action, obs, comfort, limits)
            action = clip_action(action, limits, occupied)
            after = engine.step(zone_inputs(action, g))
            rows.append(truth_row(utc[k], obs, g, action, after, comfort))
            readings = after
    return pd.DataFrame(rows, columns=list(TRUTH_COLUMNS))


TRUTH_COLUMNS = (
    "ts_utc",
    "local_time",
    "zone_temp_c",
    "zone_temp_next_c",
    "outdoor_temp_c",
    "solar_w_m2",
    "occupancy",
    "heat_lamp_w",
    "supply_airflow_m3s",
    "outdoor_airflow_m3s",
    "supply_temp_c",
    "mixed_temp_c",
    "coil_load_w",
    "zone_load_w",
    "eplus_zone_load_w",
    "low_c",
    "high_c",
    "occupied",
)


def _trend_settings(
    given: TrendLogSettings | None, seed: int, w: WeatherFile, site: SiteConfig
) -> TrendLogSettings:
    settings = given or TrendLogSettings(seed=seed + 2)
    if w.timezone != site.site.timezone:
        # the site file names one time zone; a different location's clock must carry offsets
        settings = replace(settings, timestamps="offset")
    return settings


def simulate_site(
    days: int = DEFAULT_DAYS,
    weather: str | None = None,
    regime_change: dt.date | None = DEFAULT_REGIME_CHANGE,
    out_dir: str | Path = "trends",
    seed: int = 0,
    economizer: bool = False,
    excitation: bool = True,
    start: dt.date = DEFAULT_START,
    trend_settings: TrendLogSettings | None = None,
    truth_path: str | Path | None = None,
    site: SiteConfig | None = None,
    building: Building | None = None,
    gains: GainsConfig | None = None,
    excitation_settings: ExcitationSettings | None = None,
) -> SimulationResult:
    """Run the baseline (+ excitation) for `days` days and write BMS trend logs to `out_dir`.

    Returns the ground truth, the files written, and the operating report
    (comfort_violation_ch_per_day, coil_energy_kwh, peak_coil_load_kw, per month, ...).
    `site`, `building`, `gains` and `excitation_settings` default to the virtual office (sites/virtual_office.toml,
    80 m2, up to 5 people); a fleet site (`fleet.py`) passes its own. `regime_change`
    overrides the date in `gains`.
    """
    if days < 1:
        raise ValueError(f"days must be >= 1, got {days}")
    w = resolve(weather)
    site = site or virtual_site()
    gains_config = replace(gains or GainsConfig(), regime_change=regime_change)
    limits, comfort = site.actuators, site.comfort
    controller = Guideline36Baseline(
        BaselineSettings(comfort=comfort, limits=limits, economizer=economizer)
    )
    t0 = time.perf_counter()
    truth = run_closed_loop(
        controller,
        start=start,
        days=days,
        weather=w,
        gains=OfficeGains(gains_config, seed=seed),
        excitation=Excitation(excitation_settings, seed=seed + 1) if excitation else None,
        comfort=comfort,
        limits=limits,
        building=building,
    )
    t1 = time.perf_counter()
    settings = _trend_settings(trend_settings, seed, w, site)
    files, rows = write_trend_logs(truth, Path(out_dir), w.timezone, settings)
    t2 = time.perf_counter()
    if truth_path is not None:
        Path(truth_path).parent.mkdir(parents=True, exist_ok=True)
        truth.drop(columns=["local_time"]).to_parquet(truth_path, index=False)
    report = site_report(truth) | {
        "weather": w.name,
        "start": start.isoformat(),
        "regime_change": regime_change.isoformat() if regime_change else None,
        "economizer": economizer,
        "excitation": excitation,
        "seed": seed,
    }
    return SimulationResult(
        truth=truth,
        files=files,
        rows=rows,
        report=report,
        weather=w,
        seconds={"simulate": round(t1 - t0, 2), "trend_logs": round(t2 - t1, 2)},
    )

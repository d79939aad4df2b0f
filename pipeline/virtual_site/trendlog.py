"""Turn the simulator's 15-minute ground truth into BMS-like trend exports (long CSV).

What makes them look like a real BMS: point names instead of roles, degF and CFM, a sensor
polled every minute but logged on change of value (plus an hourly heartbeat), so timestamps
are irregular and carry seconds; sensor noise and display resolution; and a few glitches --
controller outages (all points silent), single-point dropouts, fault readings (185 degF,
65535 CFM) and rows exported twice. Everything is seeded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from pipeline.constants import STEPS_PER_DAY
from pipeline.site.units import to_si


@dataclass(frozen=True)
class PointDef:
    name: str  # BMS point name
    role: str  # ThermoPilot role (sites/virtual_office.toml maps name -> role)
    unit: str
    cov: float  # change-of-value threshold, in `unit`
    noise_sd: float  # sensor noise, in `unit`
    decimals: int  # display resolution
    fault_value: float  # what the BMS shows when the sensor fails


POINTS: tuple[PointDef, ...] = (
    PointDef("RM-101.ZN-T", "zone_temp", "degF", 0.2, 0.05, 1, 185.0),
    PointDef("WX.OA-T", "outdoor_temp", "degF", 0.5, 0.1, 1, -40.0),
    PointDef("WX.SOL-RAD", "solar", "W/m2", 10.0, 2.0, 0, 9999.0),
    PointDef("RM-101.OCC-CNT", "occupancy", "count", 1.0, 0.0, 0, 255.0),
    PointDef("AHU-1.SA-CFM", "supply_airflow", "cfm", 15.0, 3.0, 0, 65535.0),
    PointDef("AHU-1.OA-CFM", "outdoor_airflow", "cfm", 10.0, 3.0, 0, 65535.0),
    PointDef("AHU-1.SA-T", "supply_temp", "degF", 0.5, 0.1, 1, 185.0),
    PointDef("AHU-1.MA-T", "mixed_temp", "degF", 0.5, 0.1, 1, 185.0),
)


@dataclass(frozen=True)
class TrendLogSettings:
    seed: int = 0
    poll_minutes: int = 1
    heartbeat_minutes: int = 60
    timestamps: Literal["naive", "offset"] = "naive"  # naive local wall clock, like most BMSs
    outages_per_30_days: float = 1.0  # all points silent for 1-6 h
    dropouts_per_30_days: float = 0.7  # one point silent for 2-12 h
    faults_per_30_days: float = 1.0  # per point: one fault reading
    duplicates_per_30_days: float = 3.0  # rows exported twice
    file_prefix: str = "virtual_office"


def _from_si(values: np.ndarray, unit: str) -> np.ndarray:
    # inverse of pipeline.site.units.to_si, for the units this writer uses
    one, zero = to_si(np.array([1.0]), unit)[0], to_si(np.array([0.0]), unit)[0]
    return (values - zero) / (one - zero)


def _signals_si(truth: pd.DataFrame) -> dict[str, tuple[np.ndarray, bool]]:
    """Per role: values at step starts, and whether the signal ramps (True) or holds."""
    fan_on = truth["supply_airflow_m3s"].to_numpy() > 0
    t_zone = truth["zone_temp_c"].to_numpy()
    return {
        "zone_temp": (t_zone, True),
        "outdoor_temp": (truth["outdoor_temp_c"].to_numpy(), True),
        "solar": (truth["solar_w_m2"].to_numpy(), True),
        "occupancy": (truth["occupancy"].to_numpy(dtype=float), False),
        "supply_airflow": (truth["supply_airflow_m3s"].to_numpy(), False),
        "outdoor_airflow": (truth["outdoor_airflow_m3s"].to_numpy(), False),
        # with the fan off the duct sensors read still air at about room temperature
        "supply_temp": (np.where(fan_on, truth["supply_temp_c"].to_numpy(), t_zone), False),
        "mixed_temp": (np.where(fan_on, truth["mixed_temp_c"].to_numpy(), t_zone), False),
    }


def _cov_select(values: list[float], threshold: float, heartbeat: int) -> list[int]:
    """Indices a change-of-value logger keeps: first, each move >= threshold, heartbeats."""
    keep = [0]
    last, last_i = values[0], 0
    for i in range(1, len(values)):
        v = values[i]
        if abs(v - last) >= threshold or i - last_i >= heartbeat:
            keep.append(i)
            last, last_i = v, i
    return keep


def _windows(
    rng: np.random.Generator, n: int, span_min: int, length_min: tuple[int, int]
) -> list[tuple[int, int]]:
    out = []
    for _ in range(n):
        length = int(rng.integers(length_min[0], length_min[1] + 1))
        start = int(rng.integers(0, max(span_min - length, 1)))
        out.append((start, start + length))
    return out


def _count(rng: np.random.Generator, per_30_days: float, days: float) -> int:
    return int(rng.poisson(per_30_days * days / 30.0))


def trend_samples(truth: pd.DataFrame, settings: TrendLogSettings | None = None) -> pd.DataFrame:
    """Long samples (ts_utc, point, value) in BMS units, glitches included, in time order."""
    s = settings or TrendLogSettings()
    rng = np.random.default_rng(s.seed)
    n_steps = len(truth)
    step_min = 15
    minutes = np.arange(0, n_steps * step_min, s.poll_minutes)
    at_step = np.minimum(minutes // step_min, n_steps - 1)
    days = n_steps / STEPS_PER_DAY
    t0 = pd.Timestamp(truth["ts_utc"].iloc[0])
    signals = _signals_si(truth)
    ramp_end = truth["zone_temp_next_c"].to_numpy()[-1]

    outages = _windows(rng, _count(rng, s.outages_per_30_days, days), len(minutes), (60, 360))
    frames = []
    for p in POINTS:
        values_si, ramps = signals[p.role]
        if ramps:  # sensors of slow quantities: linear between the 15-minute states
            knots_x = np.arange(n_steps + 1) * step_min
            end = ramp_end if p.role == "zone_temp" else values_si[-1]
            v = np.interp(minutes, knots_x, np.append(values_si, end))
        else:
            v = values_si[at_step]
        v = _from_si(v, p.unit)
        if p.noise_sd > 0:
            v = v + rng.normal(0.0, p.noise_sd, size=v.shape)
        if p.role in ("supply_airflow", "outdoor_airflow", "solar", "occupancy"):
            v = np.maximum(v, 0.0)
        v = np.round(v, p.decimals)
        idx = np.asarray(_cov_select(v.tolist(), p.cov, s.heartbeat_minutes // s.poll_minutes))
        keep = np.ones(len(idx), dtype=bool)
        dropouts = _windows(
            rng, _count(rng, s.dropouts_per_30_days / len(POINTS), days), len(minutes), (120, 720)
        )
        for a, b in outages + dropouts:
            keep &= ~((idx >= a) & (idx < b))
        idx = idx[keep]
        vals = v[idx]
        # seconds within the minute: loggers stamp when the value arrived
        offs = minutes[idx] * 60.0 + rng.uniform(0, 59, size=len(idx)).round()
        n_fault = _count(rng, s.faults_per_30_days, days)
        if n_fault and p.role != "occupancy":
            fault_at = rng.uniform(0, minutes[-1] * 60.0, size=n_fault).round()
            offs = np.concatenate([offs, fault_at])
            vals = np.concatenate([vals, np.full(n_fault, p.fault_value)])
        frames.append(pd.DataFrame({"offset_s": offs, "point": p.name, "value": vals}))
    samples = pd.concat(frames, ignore_index=True)
    n_dup = _count(rng, s.duplicates_per_30_days, days)
    if n_dup and len(samples):
        samples = pd.concat([samples, samples.sample(n=n_dup, random_state=s.seed)])
    samples = samples.sort_values(["offset_s", "point"], kind="stable", ignore_index=True)
    samples.insert(0, "ts_utc", t0 + pd.to_timedelta(samples.pop("offset_s"), unit="s"))
    return samples


def _format_timestamps(ts_utc: pd.Series, timezone: str, style: str) -> pd.Series:
    local = ts_utc.dt.tz_convert(timezone)
    if style == "naive":
        return local.dt.strftime("%Y-%m-%d %H:%M:%S")
    text = local.dt.strftime("%Y-%m-%dT%H:%M:%S%z")
    return text.str[:-2] + ":" + text.str[-2:]  # +hh:mm, ISO 8601


def write_trend_logs(
    truth: pd.DataFrame,
    out_dir: Path,
    timezone: str,
    settings: TrendLogSettings | None = None,
) -> tuple[list[Path], int]:
    """Write one long CSV (timestamp,point,value) per local calendar month; return the files
    and the number of rows. Files of earlier runs with the same prefix are replaced."""
    s = settings or TrendLogSettings()
    samples = trend_samples(truth, s)
    out_dir.mkdir(parents=True, exist_ok=True)
    for old in out_dir.glob(f"{s.file_prefix}_*.csv"):
        old.unlink()
    local = samples["ts_utc"].dt.tz_convert(timezone)
    month = local.dt.strftime("%Y-%m")
    table = pd.DataFrame(
        {
            "timestamp": _format_timestamps(samples["ts_utc"], timezone, s.timestamps),
            "point": samples["point"],
            "value": samples["value"],
        }
    )
    files = []
    for m, part in table.groupby(month.to_numpy(), sort=True):
        path = out_dir / f"{s.file_prefix}_{m}.csv"
        part.to_csv(path, index=False)
        files.append(path)
    return files, len(table)

"""The decision log of `thermopilot serve`: every step's readings, commands, who decided,
why, and what each write returned, appended to a DuckDB file (one writer: the serve
process), with a small status file beside it that others may read at any time.

`export_trends` writes the steps not yet exported as one trend export in the site's own
format ([trends] shape, [points] names and units) into the site's landing folder, so the
landing sensor ingests the building under control like any other export.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.site.config import SiteConfig
from pipeline.site.units import to_si

# role -> the SI column of the log it is exported from
EXPORTED = {
    "zone_temp": "zone_temp_c",
    "outdoor_temp": "outdoor_temp_c",
    "solar": "solar_w_m2",
    "occupancy": "occupancy",
    "supply_airflow": "supply_airflow_m3s",
    "outdoor_airflow": "outdoor_airflow_m3s",
    "supply_temp": "supply_temp_c",
}

_SCHEMA = """
CREATE TABLE IF NOT EXISTS decisions (
    seq BIGINT PRIMARY KEY,
    run_id VARCHAR NOT NULL,
    wall_utc TIMESTAMPTZ NOT NULL,
    device_time TIMESTAMP,          -- the device's local clock (naive: the site's wall clock)
    event VARCHAR NOT NULL,         -- step, writing, read_failed, relinquish, resume, skip, ...
    zone_temp_c DOUBLE, outdoor_temp_c DOUBLE, solar_w_m2 DOUBLE, occupancy DOUBLE,
    readings VARCHAR,               -- JSON: role -> {value, unit, status, age_ms}
    supply_airflow_m3s DOUBLE, outdoor_airflow_m3s DOUBLE, supply_temp_c DOUBLE,
    in_force VARCHAR,               -- JSON: the commands in force after the step (SI)
    decided_by VARCHAR,
    reasons VARCHAR,                -- JSON list
    writes VARCHAR,                 -- JSON list: {object, priority, value, ok, error}
    wrote BOOLEAN,
    heartbeat DOUBLE,
    step_ms DOUBLE,
    exported BOOLEAN DEFAULT FALSE
)
"""
COLUMNS = (
    "seq",
    "run_id",
    "wall_utc",
    "device_time",
    "event",
    "zone_temp_c",
    "outdoor_temp_c",
    "solar_w_m2",
    "occupancy",
    "readings",
    "supply_airflow_m3s",
    "outdoor_airflow_m3s",
    "supply_temp_c",
    "in_force",
    "decided_by",
    "reasons",
    "writes",
    "wrote",
    "heartbeat",
    "step_ms",
)
JSON_COLUMNS = ("readings", "in_force", "reasons", "writes")


class DecisionLog:
    """Open (or create) the log at `path`; `status.json` lives beside it."""

    def __init__(self, path: Path) -> None:
        import duckdb

        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.con = duckdb.connect(str(path))
        self.con.execute(_SCHEMA)
        self.status_path = path.with_name("status.json")
        got = self.con.execute("SELECT coalesce(max(seq), 0) FROM decisions").fetchone()
        self.seq = int(got[0]) if got else 0

    def close(self) -> None:
        self.con.close()

    def append(self, row: dict[str, Any]) -> None:
        self.seq += 1
        values = {c: row.get(c) for c in COLUMNS}
        values["seq"] = self.seq
        for c in JSON_COLUMNS:
            if values[c] is not None:
                values[c] = json.dumps(values[c], default=str)
        self.con.execute(
            f"INSERT INTO decisions ({', '.join(COLUMNS)}) VALUES ({', '.join('?' * len(COLUMNS))})",
            [values[c] for c in COLUMNS],
        )

    def last_written_step(self) -> tuple[dt.datetime, float, str] | None:
        """(device time, heartbeat, run id) of the last step whose commands were written, or
        may have been: a `writing` row is logged before the writes go out, so a serve killed
        between the writes and its `step` row does not write that step again."""
        got = self.con.execute(
            "SELECT device_time, heartbeat, run_id FROM decisions "
            "WHERE (event = 'step' AND wrote) OR event = 'writing' ORDER BY seq DESC LIMIT 1"
        ).fetchone()
        return None if got is None else (got[0], float(got[1] or 0.0), str(got[2]))

    def write_status(self, status: dict[str, Any]) -> None:
        tmp = self.status_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(status, indent=2, default=str) + "\n", encoding="utf-8")
        os.replace(tmp, self.status_path)

    def export_trends(self, site: SiteConfig, landing: Path) -> tuple[Path, int] | None:
        """The steps not yet exported, as one trend export in `landing` (written beside it,
        then renamed in: a sensor never sees half a file). Returns (file, readings) or None."""
        steps = self.con.execute(
            "SELECT seq, device_time, "
            + ", ".join(sorted(set(EXPORTED.values())))
            + ", in_force FROM decisions WHERE event = 'step' AND NOT exported ORDER BY seq"
        ).df()
        if steps.empty:
            return None
        for role in ("supply_airflow", "outdoor_airflow", "supply_temp"):  # what drove the AHU
            col = EXPORTED[role]
            steps[col] = [
                json.loads(f).get(col, np.nan) if isinstance(f, str) else np.nan
                for f in steps["in_force"]
            ]
        frame = trend_frame(steps, site)
        if frame.empty:
            return None
        landing.mkdir(parents=True, exist_ok=True)
        first, last = steps["device_time"].iloc[0], steps["device_time"].iloc[-1]
        name = f"serve_{site.site.name}_{first:%Y%m%dT%H%M}_{last:%Y%m%dT%H%M}.csv"
        tmp = landing.parent / f".{name}.tmp"
        frame.to_csv(tmp, index=False, sep=site.trends.delimiter or ",")
        os.replace(tmp, landing / name)
        seqs = [int(s) for s in steps["seq"]]
        self.con.execute(
            "UPDATE decisions SET exported = TRUE WHERE seq BETWEEN ? AND ? AND event = 'step'",
            [min(seqs), max(seqs)],
        )
        return landing / name, len(frame)


def _from_si(values: np.ndarray, unit: str) -> np.ndarray:
    zero, one = to_si(np.array(0.0), unit), to_si(np.array(1.0), unit)
    return (values - zero) / (one - zero)


def trend_frame(steps: pd.DataFrame, site: SiteConfig) -> pd.DataFrame:
    """Steps (device_time and SI columns) as an export in the site's format: its time column
    and format, its point names and units; a role the site file does not map is left out,
    and so is a reading the step did not have (NaN)."""
    fmt = site.trends.time_format or "%Y-%m-%d %H:%M:%S"
    times = pd.to_datetime(steps["device_time"]).dt.strftime(fmt)
    columns: dict[str, pd.Series] = {}
    for role, col in EXPORTED.items():
        if role not in site.points or col not in steps:
            continue
        spec = site.points[role]
        # 4 decimals: BACnet's REAL carries about 7 significant digits, no more to keep
        values = _from_si(steps[col].to_numpy(dtype=float), spec.unit).round(4)
        columns[spec.column] = pd.Series(values, index=steps.index)
    t = site.trends
    if t.shape == "wide":
        wide = pd.DataFrame({t.time_column: times, **columns})
        return wide.dropna(how="all", subset=list(columns))
    parts = [
        pd.DataFrame({t.time_column: times, t.point_column: name, t.value_column: values})
        for name, values in columns.items()
    ]
    long = pd.concat(parts, ignore_index=True).dropna(subset=[t.value_column])
    return long.reset_index(drop=True)


HEARTBEAT_STALE_S = 2 * 15 * 60  # two missed steps: the supervisor is gone or stuck


def read_status(path: Path) -> dict[str, Any] | None:
    """A serve's status.json, or None when there is none (or it is being replaced)."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def status_metadata(status: dict[str, Any], now: dt.datetime) -> dict[str, Any]:
    """What the Dagster UI shows of a served site: the last heartbeat and its age, the share
    of steps the policy decided, whether the commands are relinquished, why it stopped."""
    last = dt.datetime.fromisoformat(str(status["last_step_wall_utc"]))
    age = (now - last).total_seconds()
    stopped = status.get("stopped")
    return {
        "state": "stopped"
        if stopped
        else ("relinquished" if status.get("relinquished") else "serving"),
        "last_heartbeat": float(status.get("heartbeat") or 0.0),
        "last_step_utc": last.isoformat(timespec="seconds"),
        "heartbeat_age_s": round(age, 1),
        "heartbeat_stale": bool(not stopped and age > HEARTBEAT_STALE_S),
        "last_device_time": str(status.get("last_device_time")),
        "steps": int(status.get("steps") or 0),
        "policy_share": float(status["policy_share"])
        if status.get("policy_share") is not None
        else 0.0,
        "decided_by": json.dumps(status.get("decided_by") or {}, sort_keys=True),
        "dry_run": bool(status.get("dry_run")),
        "device": str(status.get("device")),
        "run_id": str(status.get("run_id")),
        "stopped": str(stopped or ""),
    }

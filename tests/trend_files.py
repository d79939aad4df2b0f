"""Small synthetic BMS exports and site files for tests (written to tmp folders)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

WIDE_SITE = """
[site]
name = "test-wide"
timezone = "America/New_York"
[trends]
shape = "wide"
time_column = "Time"
{extra_trends}
[points]
zone_temp    = {{ column = "ZN-T",  unit = "{zone_unit}" }}
outdoor_temp = {{ column = "OA-T",  unit = "degF" }}
solar        = {{ column = "SOL",   unit = "W/m2" }}
occupancy    = {{ column = "OCC",   unit = "count" }}
hvac_load    = {{ column = "LOAD",  unit = "kW" }}
"""

LONG_SITE = """
[site]
name = "test-long"
timezone = "America/New_York"
[trends]
shape = "long"
time_column = "timestamp"
[points]
zone_temp       = { column = "RM1.ZN-T",  unit = "degF" }
outdoor_temp    = { column = "OAT",       unit = "degF" }
solar           = { column = "SOLAR",     unit = "W/m2" }
occupancy       = { column = "RM1.OCC",   unit = "count" }
supply_airflow  = { column = "AHU1.SA-F", unit = "cfm" }
supply_temp     = { column = "AHU1.SA-T", unit = "degF" }
[cleaning]
max_fill_minutes = 60
max_hold_minutes = 60
"""


def write_site(dir_: Path, text: str, name: str = "site.toml") -> Path:
    p = dir_ / name
    p.write_text(text)
    return p


def wide_site(dir_: Path, zone_unit: str = "degF", extra_trends: str = "") -> Path:
    return write_site(dir_, WIDE_SITE.format(zone_unit=zone_unit, extra_trends=extra_trends))


def wide_frame(
    start: str = "2024-06-03 00:00", periods: int = 96, freq: str = "15min"
) -> pd.DataFrame:
    t = pd.date_range(start, periods=periods, freq=freq)
    i = pd.RangeIndex(periods)
    return pd.DataFrame(
        {
            "Time": t.strftime("%m/%d/%Y %H:%M"),
            "ZN-T": (72 + (i % 8) * 0.25).astype(str),
            "OA-T": (80 + (i % 5)).astype(str),
            "SOL": ((i % 10) * 50).astype(str),
            "OCC": (i % 3).astype(str),
            "LOAD": (-2.0 - (i % 4) * 0.1).astype(str),
        }
    )


def write_wide(dir_: Path, df: pd.DataFrame, name: str = "trend.csv", sep: str = ",") -> Path:
    p = dir_ / name
    df.to_csv(p, index=False, sep=sep)
    return p


def write_parquet(dir_: Path, df: pd.DataFrame, name: str = "trend.parquet") -> Path:
    p = dir_ / name
    df.to_parquet(p, index=False)
    return p


def with_points(site_text: str, **changes: str) -> str:
    """The site file with some points' specs replaced, e.g. hvac_load='column = "LOAD", unit = "W"'."""
    lines = []
    for line in site_text.splitlines():
        role = line.split("=", 1)[0].strip()
        lines.append(f"{role} = {{ {changes[role]} }}" if role in changes else line)
    return "\n".join(lines) + "\n"


def with_trends(site_text: str, extra: str) -> str:
    """The site file with more keys in its [trends] table."""
    return site_text.replace("[points]", f"{extra}\n[points]", 1)


def run_cli(*argv: str) -> tuple[int, list[str], list[str]]:
    """`thermopilot ARGV` in this process: exit code, stdout lines, stderr lines."""
    import contextlib
    import io

    from pipeline.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(argv))
    return rc, out.getvalue().splitlines(), err.getvalue().splitlines()

"""Private development helper: the clean 15-minute frame of the shared link_office_2021 set.

Stands in for `pipeline.trends.ingest.load_clean` in tests and benchmarks of the model only;
the data is read from the shared folder at run time, never copied into the repository.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.paths import shared_data_dir


def link_office_csv() -> Path:
    return shared_data_dir() / "link_office_2021" / "link_office_2021.csv"


def _f_to_c(f: pd.Series) -> pd.Series:
    return (f - 32.0) * 5.0 / 9.0


def load_link_office(path: Path | None = None) -> pd.DataFrame:
    """The shared CSV as the clean-table contract (SI units, UTC, gap_flag 0, one regime)."""
    raw = pd.read_csv(path or link_office_csv())
    local = pd.to_datetime(raw["Time"], format="%m/%d/%Y %H:%M")
    ts = local.dt.tz_localize("America/New_York", ambiguous="NaT", nonexistent="NaT")
    hours = local.dt.hour + local.dt.minute / 60.0
    return pd.DataFrame(
        {
            "ts_utc": ts.dt.tz_convert("UTC"),
            "zone_temp_c": _f_to_c(raw["temp_zone_0"]),
            "outdoor_temp_c": _f_to_c(raw["temp_outdoor"]),
            "solar_w_m2": raw["solar"].astype(float),
            "occupancy": raw["occ_0"].astype(float),
            "hvac_load_w": raw["phvac_0"].astype(float),
            "tod_sin": np.sin(2 * np.pi * hours / 24.0),
            "tod_cos": np.cos(2 * np.pi * hours / 24.0),
            "regime": "default",
            "gap_flag": 0,
        }
    )

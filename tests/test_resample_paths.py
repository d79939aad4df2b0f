"""trends_resampled bins a wide file's records a record at a time (every role of an interior
record shares its hold) and everything else a sample at a time. The same readings ingested as
wide files and as long files (whose samples all take the per-sample path) must give the same
table, bit for bit: the parts' sums are exact (DECIMAL), so how a bin was split cannot show."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import sqlmodels
from pipeline.site.config import load_site
from pipeline.trends import ingest
from tests.trend_files import WIDE_SITE, with_points

CLEANING = "[cleaning]\nmax_hold_minutes = 20\nmax_hold_minutes_cov = 45\nmax_fill_minutes = 30\n"
# the test site of tests/trend_files.py, its load in W as generated here, short hold limits
WIDE = (
    with_points(
        WIDE_SITE.format(zone_unit="degF", extra_trends=""),
        hvac_load='column = "LOAD", unit = "W"',
    )
    + CLEANING
)
LONG = WIDE.replace(
    'shape = "wide"', 'shape = "long"\npoint_column = "point"\nvalue_column = "value"'
)


def _frame(seed: int, start: str, minutes: int) -> pd.DataFrame:
    """1-minute readings with gaps of 2 to 90 minutes (some beyond the hold limits)."""
    rng = np.random.default_rng(seed)
    t = pd.date_range(start, periods=minutes, freq="1min")
    keep = np.ones(minutes, bool)
    for s in rng.integers(0, minutes - 100, 12):
        keep[s : s + int(rng.integers(2, 90))] = False
    n = int(keep.sum())
    return pd.DataFrame(
        {
            "Time": t[keep].strftime("%Y-%m-%dT%H:%M:%S"),
            "ZN-T": np.round(72 + rng.normal(0, 1, n), 3),
            "OA-T": np.round(60 + rng.normal(0, 5, n), 2),
            "SOL": np.round(rng.uniform(0, 600, n), 1),
            "OCC": rng.integers(0, 4, n),
            "LOAD": np.round(rng.normal(-2000, 300, n), 1),
        }
    )


def _scenarios(seed: int) -> dict[str, list[pd.DataFrame]]:
    a = _frame(seed, "2024-06-03 00:00", 3 * 1440)
    b = _frame(seed + 1, "2024-06-06 00:07", 1440)  # right after a: a's last record holds to b
    # another export of zone_temp over part of a's span: the same readings (no conflict) and
    # readings of its own half a minute after a's, so the two files' samples interleave
    z = a.iloc[1000:2500][["Time", "ZN-T"]]
    half = z.assign(
        Time=(pd.to_datetime(z["Time"]) + pd.Timedelta(seconds=30)).dt.strftime(
            "%Y-%m-%dT%H:%M:%S"
        ),
        **{"ZN-T": z["ZN-T"] + 0.5},
    )
    z = pd.concat([z, half]).sort_values("Time")
    return {
        "one file": [a],
        "two files back to back": [b, a],
        "a file of one point overlapping another": [a, z],  # zone_temp overlaps, the rest not
    }


def _long(df: pd.DataFrame) -> pd.DataFrame:
    return df.melt(id_vars="Time", var_name="point", value_name="value").dropna()


def _resampled(tmp: Path, site_text: str, frames: list[pd.DataFrame]) -> list[tuple]:
    tmp.mkdir()
    site_path = tmp / "site.toml"
    site_path.write_text(site_text)
    files = []
    for i, df in enumerate(frames):
        files.append(tmp / f"f{i}.csv")
        df.to_csv(files[-1], index=False)
    with ingest.connect(tmp / "w.duckdb") as con:
        ingest.ingest_files(con, load_site(site_path), files)
        sqlmodels.run_models(con)
        return con.execute(
            "select role, ts_utc, value, coverage from trends_resampled order by role, ts_utc"
        ).fetchall()


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(
    "scenario", ["one file", "two files back to back", "a file of one point overlapping another"]
)
def test_records_and_samples_bin_alike(tmp_path: Path, seed: int, scenario: str) -> None:
    frames = _scenarios(seed)[scenario]
    wide = _resampled(tmp_path / "wide", WIDE, frames)
    long = _resampled(tmp_path / "long", LONG, [_long(df) for df in frames])
    assert len(wide) > 5 * 3 * 96 * 0.8  # five points, about three days of bins
    assert wide == long


def test_the_wide_part_is_stored_wide(tmp_path: Path) -> None:
    """A wide file's records are one row each in raw_records (none in raw_long), and raw_trends
    gives one row per sample all the same."""
    df = _scenarios(0)["one file"][0]
    _resampled(tmp_path / "w", WIDE, [df])
    with ingest.connect(tmp_path / "w" / "w.duckdb") as con:
        assert con.execute("select count(*) from raw_records").fetchone()[0] == len(df)
        assert con.execute("select count(*) from raw_long").fetchone()[0] == 0
        assert con.execute("select count(*) from raw_trends").fetchone()[0] == 5 * len(df)


def test_raw_records_has_a_column_for_each_role_stored(tmp_path: Path) -> None:
    """A role's column appears the first time a wide file stores it (zone_temp is always there):
    the record path never aggregates a column that is all NULL."""
    from pipeline.trends.warehouse import record_roles

    df = _scenarios(0)["one file"][0]
    _resampled(tmp_path / "long", LONG, [_long(df)])
    with ingest.connect(tmp_path / "long" / "w.duckdb") as con:
        assert record_roles(con) == ["zone_temp"]
    sparse = df.assign(**{"SOL": df["SOL"].where(df.index % 2 == 0)})  # multi-rate: raw_long
    _resampled(tmp_path / "wide", WIDE, [sparse])
    with ingest.connect(tmp_path / "wide" / "w.duckdb") as con:
        assert record_roles(con) == ["zone_temp", "outdoor_temp", "occupancy", "hvac_load"]
        stored = con.execute(
            "select stored_in, count(*) from raw_trends where role = 'solar' group by all"
        ).fetchall()
        assert stored == [("raw_long", (len(df) + 1) // 2)]

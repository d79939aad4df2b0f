"""Ingest raw exports into the DuckDB warehouse and build the clean 15-minute table.

Tables (all carry `site`):
  raw_files    one row per distinct file content ever ingested (sha256, source, archive copy)
  raw_trends   kept samples in SI units, with the file and line they came from
  quarantine   records that failed validation, with the reason
  site_points  the site file's point map (rewritten from the site file at each ingest)
then the SQL models of dbt_like_sql/ (stg_trends -> trends_resampled -> trends_15min), and
clean_15min: trends_15min plus local time of day and regime, in DuckDB and as parquet.
"""

from __future__ import annotations

import shutil
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import duckdb
import numpy as np
import pandas as pd

from pipeline import paths, sqlmodels
from pipeline.site.config import SiteConfig
from pipeline.site.units import ROLES, default_kind
from pipeline.trends import regimes
from pipeline.trends.clean_table import file_sha256
from pipeline.trends.read import ParsedFile, read_trend_file

SCHEMA = """
create table if not exists raw_files (
    site varchar, sha256 varchar, source_path varchar, archived_path varchar,
    ingest_seq bigint, ingested_at timestamptz, rows_in bigint, rows_kept bigint,
    rows_quarantined bigint, primary key (site, sha256));
create table if not exists raw_trends (
    site varchar, sha256 varchar, ingest_seq bigint, line bigint, point varchar,
    role varchar, ts_utc timestamptz, value double);
create table if not exists quarantine (
    site varchar, sha256 varchar, source_path varchar, line bigint, point varchar,
    raw_timestamp varchar, raw_value varchar, reason varchar);
create table if not exists site_points (
    site varchar, role varchar, point varchar, unit varchar, kind varchar,
    max_hold_s bigint, max_fill_s bigint);
"""

CLEAN_COLUMNS = [
    "ts_utc",
    "zone_temp_c",
    "outdoor_temp_c",
    "solar_w_m2",
    "occupancy",
    "hvac_load_w",
    "supply_airflow_m3s",
    "outdoor_airflow_m3s",
    "supply_temp_c",
    "mixed_temp_c",
    "tod_sin",
    "tod_cos",
    "regime",
    "gap_flag",
]


@dataclass
class FileResult:
    path: str
    sha256: str
    skipped: bool  # content already ingested
    rows_in: int = 0
    rows_kept: int = 0
    rows_quarantined: int = 0
    quarantine_reasons: dict[str, int] = field(default_factory=dict)


@dataclass
class IngestSummary:
    site: str
    files: list[FileResult]

    @property
    def rows_in(self) -> int:
        return sum(f.rows_in for f in self.files)

    @property
    def rows_kept(self) -> int:
        return sum(f.rows_kept for f in self.files)

    @property
    def rows_quarantined(self) -> int:
        return sum(f.rows_quarantined for f in self.files)

    @property
    def quarantine_reasons(self) -> dict[str, int]:
        total: Counter[str] = Counter()
        for f in self.files:
            total.update(f.quarantine_reasons)
        return dict(total.most_common())

    def as_dict(self) -> dict[str, Any]:
        return {
            "site": self.site,
            "rows_in": self.rows_in,
            "rows_kept": self.rows_kept,
            "rows_quarantined": self.rows_quarantined,
            "quarantine_reasons": self.quarantine_reasons,
            "files": [asdict(f) for f in self.files],
        }


def connect(database: str | Path | None = None) -> duckdb.DuckDBPyConnection:
    con = duckdb.connect(str(database or paths.warehouse_path()))
    ensure_schema(con)
    return con


def ensure_schema(con: Any) -> None:
    con.execute(SCHEMA)


def write_site_points(con: Any, site: SiteConfig) -> None:
    rows = [
        (
            site.site.name,
            role,
            spec.column,
            spec.unit,
            kind := spec.kind or default_kind(role),
            int(
                site.cleaning.max_hold_minutes_cov
                if kind == "cov"
                else site.cleaning.max_hold_minutes
            )
            * 60,
            int(site.cleaning.max_fill_minutes) * 60,
        )
        for role, spec in site.points.items()
    ]
    con.execute("delete from site_points where site = ?", [site.site.name])
    con.executemany("insert into site_points values (?, ?, ?, ?, ?, ?, ?)", rows)


def ingest_files(con: Any, site: SiteConfig, files: Iterable[str | Path]) -> IngestSummary:
    """Validate and load each file once (by content hash); archive it unchanged.

    Every file is parsed before anything is written, so an unreadable file (TrendFileError)
    leaves the warehouse as it was.
    """
    ensure_schema(con)
    name = site.site.name
    parsed: list[tuple[Path, str, ParsedFile | None]] = []
    seen: set[str] = set()
    for f in files:
        path = Path(f)
        digest = file_sha256(path) if path.exists() else ""
        known = (
            digest in seen
            or con.execute(
                "select 1 from raw_files where site = ? and sha256 = ?", [name, digest]
            ).fetchone()
        )
        seen.add(digest)
        parsed.append((path, digest, None if known else read_trend_file(path, site)))

    write_site_points(con, site)
    results: list[FileResult] = []
    for path, digest, pf in parsed:
        if pf is None:
            results.append(FileResult(str(path), digest, skipped=True))
            continue
        seq = int(
            con.execute("select coalesce(max(ingest_seq), 0) + 1 from raw_files").fetchone()[0]
        )
        archived = paths.raw_archive_dir(name) / f"{digest[:16]}__{path.name}"
        if not archived.exists():
            shutil.copy2(path, archived)
        samples = pf.samples.assign(site=name, sha256=digest, ingest_seq=seq)[
            ["site", "sha256", "ingest_seq", "line", "point", "role", "ts_utc", "value"]
        ]
        quarantine = pf.quarantine.assign(site=name, sha256=digest, source_path=str(path))[
            [
                "site",
                "sha256",
                "source_path",
                "line",
                "point",
                "raw_timestamp",
                "raw_value",
                "reason",
            ]
        ].astype({"raw_timestamp": str, "raw_value": str})
        con.execute("begin")
        try:
            con.register("new_samples", samples)
            con.register("new_quarantine", quarantine)
            con.execute("insert into raw_trends select * from new_samples")
            con.execute("insert into quarantine select * from new_quarantine")
            con.execute(
                "insert into raw_files values (?, ?, ?, ?, ?, now(), ?, ?, ?)",
                [
                    name,
                    digest,
                    str(path.resolve()),
                    str(archived),
                    seq,
                    pf.rows_in,
                    pf.rows_kept,
                    pf.rows_quarantined,
                ],
            )
            con.execute("commit")
        except Exception:
            con.execute("rollback")
            raise
        finally:
            con.unregister("new_samples")
            con.unregister("new_quarantine")
        reasons = dict(Counter(pf.quarantine["reason"]).most_common())
        results.append(
            FileResult(
                str(path), digest, False, pf.rows_in, pf.rows_kept, pf.rows_quarantined, reasons
            )
        )
    return IngestSummary(name, results)


def time_of_day_features(ts_utc: pd.Series, tz: str) -> tuple[np.ndarray, np.ndarray]:
    local = ts_utc.dt.tz_convert(tz)
    hours = local.dt.hour + local.dt.minute / 60.0
    angle = 2 * np.pi * hours.to_numpy() / 24.0
    return np.sin(angle), np.cos(angle)


def build_clean(con: Any, site: SiteConfig, run_sql: bool = True) -> pd.DataFrame:
    """Run the SQL models (unless Dagster already did) and assemble clean_15min for a site."""
    if run_sql:
        sqlmodels.run_models(con)
    df = con.execute(
        "select * exclude (site) from trends_15min where site = ? order by ts_utc", [site.site.name]
    ).df()
    if df.empty:
        raise ValueError(f"site {site.site.name!r}: no clean data (were any rows kept at ingest?)")
    df["ts_utc"] = pd.to_datetime(df["ts_utc"], utc=True)
    df["tod_sin"], df["tod_cos"] = time_of_day_features(df["ts_utc"], site.site.timezone)
    df["regime"] = regimes.regime_labels(
        df["ts_utc"], regimes.all_boundaries(site, regimes.recorded_regimes(con, site))
    )
    df["gap_flag"] = df["gap_flag"].astype("int8")
    return df[CLEAN_COLUMNS]


def write_clean(con: Any, site: SiteConfig, df: pd.DataFrame, parquet: Path | None = None) -> Path:
    parquet = parquet or paths.clean_parquet_path(site.site.name)
    parquet.parent.mkdir(parents=True, exist_ok=True)
    df.to_parquet(parquet, index=False)
    con.register("new_clean", df)
    try:
        con.execute(
            "create table if not exists clean_15min as "
            "select ''::varchar as site, * from new_clean limit 0"
        )
        con.execute("delete from clean_15min where site = ?", [site.site.name])
        con.execute(
            "insert into clean_15min by name select ?::varchar as site, * from new_clean",
            [site.site.name],
        )
    finally:
        con.unregister("new_clean")
    return parquet


def load_clean(
    site: SiteConfig, files: Iterable[str | Path], database: str | Path | None = None
) -> pd.DataFrame:
    """Clean table for `files`: read directly if they are clean parquet, else ingest them."""
    paths_ = [Path(f) for f in files]
    if paths_ and all(f.suffix == ".parquet" for f in paths_):
        frames = [pd.read_parquet(f) for f in paths_]
        if all({"ts_utc", "zone_temp_c", "gap_flag"} <= set(fr.columns) for fr in frames):
            return pd.concat(frames).sort_values("ts_utc").reset_index(drop=True)
    with connect(database) as con:
        ingest_files(con, site, paths_)
        df = build_clean(con, site)
        write_clean(con, site, df)
    return df


def coverage_by_point(df: pd.DataFrame) -> dict[str, float]:
    """Share of steps with a measured (not filled, not missing) value, per clean column."""
    cols = [
        ROLES[r][1] for r in ROLES if ROLES[r][1] in df.columns and df[ROLES[r][1]].notna().any()
    ]
    return {c: float(df[c].notna().mean()) for c in cols}

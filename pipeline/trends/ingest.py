"""Ingest raw exports into the DuckDB warehouse and build the clean 15-minute table.

A file's identity is its content (sha256); what was derived from it depends on the site file
too. Every file is archived unchanged, and raw_files records the site-file keys its samples
were derived with (`SiteConfig.derivation_spec`). When those keys change (a unit, a column, the
time zone, a range), or with `reprocess=True`, every archived file of the site is derived again
from the archive, so a corrected site file corrects raw_trends, quarantine and everything after.

Tables: see pipeline/trends/warehouse.py. Then the SQL models of dbt_like_sql/ (stg_trends ->
trends_resampled -> trends_15min), and clean_15min: trends_15min plus local time of day and
regime, in DuckDB and as parquet.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline import paths, sqlmodels
from pipeline.site.config import SiteConfig
from pipeline.site.units import ROLES, clean_column, default_kind
from pipeline.trends import conflicts, source, stage
from pipeline.trends.clean_table import file_sha256
from pipeline.trends.errors import TrendFileError
from pipeline.trends.timestamps import sql_str
from pipeline.trends.warehouse import (
    WarehouseBusy,
    add_record_roles,
    connect,
    delete_samples,
    ensure_schema,
)

if TYPE_CHECKING:  # numpy, pandas and pyarrow are imported where used (CLI start-up time)
    import pandas as pd

__all__ = ["WarehouseBusy", "connect", "ensure_schema", "ingest_files", "build_clean"]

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
# the clean parquet says whose it is, so a model is never fitted on another site's table
PARQUET_SITE_KEY = b"thermopilot.site"


@dataclass
class FileResult:
    path: str
    sha256: str
    skipped: bool  # content already ingested with this site file
    rows_in: int = 0
    rows_kept: int = 0
    rows_quarantined: int = 0
    quarantine_reasons: dict[str, int] = field(default_factory=dict)
    rederived: bool = False  # derived again from the archive (site file changed, or reprocess)
    missing_points: list[str] = field(default_factory=list)  # mapped, but not in this file


@dataclass
class IngestSummary:
    site: str
    files: list[FileResult]
    site_file_changed: str | None = None  # what changed since the files were derived
    conflicts: dict[str, Any] = field(default_factory=dict)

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
            "site_file_changed": self.site_file_changed,
            "conflicts": self.conflicts,
        }


@dataclass(frozen=True)
class _Planned:
    """One file to derive in this run: where to read it, and under which ingest_seq."""

    src: source.Source
    source_path: str  # as recorded in raw_files (the user's path)
    seq: int
    new: bool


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


def site_fingerprint(site: SiteConfig) -> tuple[str, str]:
    spec = json.dumps(site.derivation_spec(), sort_keys=True)
    return hashlib.sha256(spec.encode()).hexdigest()[:16], spec


def ingest_files(
    con: Any,
    site: SiteConfig,
    files: Iterable[str | Path],
    reprocess: bool = False,
    now: pd.Timestamp | None = None,
) -> IngestSummary:
    """Validate and load each file once (by content); archive it unchanged; derive every
    archived file again when the site file's derivation keys changed (or `reprocess`).

    All of it is one transaction: a file that cannot be read (TrendFileError) leaves the
    warehouse as it was.
    """
    ensure_schema(con)
    name = site.site.name
    fingerprint, spec = site_fingerprint(site)
    archive = paths.raw_archive_dir(name)
    source.remove_stale_parts(archive)
    parts: list[Path] = []  # the snapshots; whatever was not renamed into the archive goes
    try:
        given = []
        for f in files:  # each read once, into a snapshot beside the archive (see source.py)
            data, sha, mtime = source.snapshot(Path(f), archive, site.trends.max_file_mb)
            parts.append(data)
            given.append(source.inspect(Path(f), site.trends.delimiter, data, sha, mtime))
        return _ingest(con, site, given, reprocess, now, fingerprint, spec)
    finally:
        for part in parts:
            part.unlink(missing_ok=True)


def _ingest(
    con: Any,
    site: SiteConfig,
    given: list[source.Source],
    reprocess: bool,
    now: pd.Timestamp | None,
    fingerprint: str,
    spec: str,
) -> IngestSummary:
    name = site.site.name
    known = _known_files(con, name)
    change = _site_change(known, spec, reprocess)
    con.execute("begin")
    try:
        write_site_points(con, site)
        if change:
            delete_samples(con, "site = ?", [name])
            con.execute("delete from quarantine where site = ?", [name])
        plan, skipped = _plan(con, site, given, known, rederive=change is not None)
        staged = {p.seq: _derive(con, site, p, fingerprint, spec, now) for p in plan}
        settled = conflicts.settle(con, site, [p.seq for p in plan])
        _recount(con, name)
        results = _results(con, name, plan, staged, skipped)
        con.execute("commit")
    except BaseException:
        con.execute("rollback")
        raise
    return IngestSummary(name, results, change, settled.as_dict())


def _known_files(con: Any, name: str) -> dict[str, dict[str, Any]]:
    rows = con.execute(
        "select sha256, source_path, archived_path, ingest_seq, site_fingerprint, site_spec "
        "from raw_files where site = ? order by ingest_seq",
        [name],
    ).fetchall()
    keys = ("sha256", "source_path", "archived_path", "ingest_seq", "fingerprint", "spec")
    return {r[0]: dict(zip(keys, r, strict=True)) for r in rows}


def _site_change(known: dict[str, dict[str, Any]], spec: str, reprocess: bool) -> str | None:
    """Why the archived files must be derived again (None: they need not)."""
    stale = [k for k in known.values() if k["spec"] != spec]
    if reprocess and known:
        return "reprocess requested"
    if not stale:
        return None
    if stale[0]["spec"] is None:
        return "derived by an earlier version of ThermoPilot"
    return describe_change(json.loads(stale[0]["spec"]), json.loads(spec))


def describe_change(old: dict[str, Any], new: dict[str, Any], at: str = "") -> str:
    """'points.zone_temp.unit: 'degC' -> 'degF'', for every key that differs."""
    out = []
    for key in sorted(set(old) | set(new)):
        a, b, path = old.get(key), new.get(key), f"{at}{key}"
        if isinstance(a, dict) and isinstance(b, dict):
            inner = describe_change(a, b, f"{path}.")
            out += [inner] if inner else []
        elif a != b:
            out.append(f"{path}: {a!r} -> {b!r}")
    return "; ".join(out)


def _plan(
    con: Any,
    site: SiteConfig,
    given: list[source.Source],
    known: dict[str, dict[str, Any]],
    rederive: bool,
) -> tuple[list[_Planned], list[FileResult]]:
    """Archived files to derive again (when `rederive`), then each new content once."""
    # a file given again whose archived copy is damaged restores it (and is read from there)
    given = [_restore(s, known[s.sha256]) if s.sha256 in known else s for s in given]
    by_sha = {s.sha256: s for s in given}
    plan: list[_Planned] = []
    if rederive:
        for k in known.values():
            src = by_sha.get(k["sha256"]) or _archived(k, site)
            plan.append(_Planned(src, k["source_path"], int(k["ingest_seq"]), new=False))
    skipped: list[FileResult] = []
    seen = set(known)
    seq = int(con.execute("select coalesce(max(ingest_seq), 0) from raw_files").fetchone()[0])
    for s in given:
        if s.sha256 in seen:
            if not rederive:
                skipped.append(FileResult(str(s.path), s.sha256, skipped=True))
            continue
        seen.add(s.sha256)
        seq += 1
        plan.append(_Planned(s, str(s.path.resolve()), seq, new=True))
    return plan, skipped


def _archived(k: dict[str, Any], site: SiteConfig) -> source.Source:
    """An archived file to derive again: its bytes must hash to the sha256 recorded when it was
    ingested (a copy cut short or changed is refused, never read)."""
    path = Path(k["archived_path"])
    if not path.is_file():
        raise TrendFileError(
            path,
            None,
            f"the archived copy of {k['source_path']} is missing, so it cannot be derived again "
            "(restore it, or give the original file on the command line)",
        )
    if file_sha256(path) != k["sha256"]:
        raise TrendFileError(
            path,
            None,
            f"the archived copy of {k['source_path']} does not hash to the sha256 recorded at "
            f"ingest ({k['sha256'][:16]}...): it was cut short or changed, so it is not derived "
            "again (give the original file on the command line to restore it)",
        )
    return source.inspect(path, site.trends.delimiter, sha256=k["sha256"])


def _restore(src: source.Source, k: dict[str, Any]) -> source.Source:
    """The given file as its archived copy, once that copy hashes right (restored from the
    given snapshot where it was missing, cut short or changed)."""
    target = Path(k["archived_path"])
    target.parent.mkdir(parents=True, exist_ok=True)
    _archive(src, target)
    return replace(src, data=target)


def _archive(src: source.Source, target: Path) -> None:
    """Put a snapshot in the archive under its final name, atomically: a complete, fsynced
    file renamed into place (a crash leaves the old state or the new, never a partial copy
    under the full name). A copy already there is kept only if its bytes hash right."""
    if src.data is None or not src.data.exists():
        return
    if target.is_file() and file_sha256(target) == src.sha256:
        return
    os.replace(src.data, target)
    dir_fd = os.open(target.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # the rename itself survives a power cut
    finally:
        os.close(dir_fd)


def _derive(
    con: Any, site: SiteConfig, p: _Planned, fingerprint: str, spec: str, now: pd.Timestamp | None
) -> stage.Staged:
    """Stage one file, write its samples and quarantined records, archive it, record it."""
    name = site.site.name
    staged = stage.stage(con, p.src, site, now)
    records = stage.records_sql(staged, name, p.seq)
    if records:
        add_record_roles(con, stage.record_roles(staged))
        con.execute(f"insert into raw_records by name {records}")
    long = stage.long_samples_sql(staged, name, p.seq)
    if long:
        con.execute(f"insert into raw_long ({stage.RAW_LONG_COLUMNS}) {long}")
    con.execute(f"insert into quarantine {stage.quarantine_sql(staged, name, p.source_path)}")
    stage.drop(con)
    if p.new:
        archived = paths.raw_archive_dir(name) / f"{p.src.sha256[:16]}__{p.src.path.name}"
        _archive(p.src, archived)  # before the commit: a recorded file is always archived
        con.execute(
            "insert into raw_files (site, sha256, source_path, archived_path, ingest_seq, "
            "ingested_at, rows_in, file_mtime, shape) values (?, ?, ?, ?, ?, now(), ?, ?, ?)",
            [
                name,
                p.src.sha256,
                p.source_path,
                str(archived),
                p.seq,
                staged.rows_in,
                p.src.mtime,
                staged.shape,
            ],
        )
    con.execute(
        "update raw_files set rows_in = ?, site_fingerprint = ?, site_spec = ?, shape = ? "
        "where site = ? and sha256 = ?",
        [staged.rows_in, fingerprint, spec, staged.shape, name, p.src.sha256],
    )
    return staged


def _recount(con: Any, name: str) -> None:
    """Kept and quarantined per file from the tables themselves (conflicts move records)."""
    con.execute(
        """
        update raw_files set rows_quarantined = coalesce(q.n, 0),
                             rows_kept = raw_files.rows_in - coalesce(q.n, 0)
        from (select f.sha256, count(q.sha256) as n from raw_files f
              left join quarantine q on q.site = f.site and q.sha256 = f.sha256
              where f.site = ? group by f.sha256) q
        where raw_files.site = ? and raw_files.sha256 = q.sha256
        """,
        [name, name],
    )


def _results(
    con: Any,
    name: str,
    plan: list[_Planned],
    staged: dict[int, stage.Staged],
    skipped: list[FileResult],
) -> list[FileResult]:
    reasons: dict[str, Counter[str]] = {}
    for sha, reason, n in con.execute(
        "select sha256, reason, count(*) from quarantine where site = ? group by all", [name]
    ).fetchall():
        reasons.setdefault(sha, Counter())[reason] = int(n)
    out = []
    for p in plan:
        st, sha = staged[p.seq], p.src.sha256
        quarantined = sum(reasons.get(sha, Counter()).values())
        out.append(
            FileResult(
                p.source_path if not p.new else str(p.src.path),
                sha,
                skipped=False,
                rows_in=st.rows_in,
                rows_kept=st.rows_in - quarantined,
                rows_quarantined=quarantined,
                quarantine_reasons=dict(reasons.get(sha, Counter()).most_common()),
                rederived=not p.new,
                missing_points=st.points_missing,
            )
        )
    return out + skipped


# ---- the clean table -------------------------------------------------------------------------


def roles_without_data(df: pd.DataFrame, site: SiteConfig) -> list[str]:
    """Mapped roles of which no file had a single reading."""
    return [r for r in site.points if clean_column(r) not in df or df[clean_column(r)].isna().all()]


def build_clean(con: Any, site: SiteConfig, run_sql: bool = True) -> pd.DataFrame:
    """Run the SQL models (unless Dagster already did) and assemble clean_15min for a site."""
    import pandas as pd

    if run_sql:
        sqlmodels.run_models(con, count=False)
    _require_clean(con, site)
    df = con.execute(clean_sql(con, site)).df()
    df["ts_utc"] = pd.to_datetime(df["ts_utc"], utc=True)
    return df[CLEAN_COLUMNS]


def _require_clean(con: Any, site: SiteConfig) -> None:
    n = con.execute("select count(*) from trends_15min where site = ?", [site.site.name]).fetchone()
    if not n[0]:
        raise ValueError(f"site {site.site.name!r}: no clean data ({_why_no_data(con, site)})")


def clean_sql(con: Any, site: SiteConfig) -> str:
    """SQL: clean_15min of a site (CLEAN_COLUMNS, in time order): trends_15min with the local
    time of day (its sine and cosine, _time_of_day), the regime
    in force, and gap_flag 2 wherever a mapped point has no value (a step with a point missing
    is a gap, never "measured"; a point missing from every file leaves its column NULL: every
    step is then a long gap)."""
    name = site.site.name
    local = f"timezone({sql_str(site.site.timezone)}, ts_utc)"
    minute = f"hour({local}) * 60 + minute({local})"
    minutes = [
        int(r[0])
        for r in con.execute(
            f"select distinct {minute} from trends_15min where site = ? order by 1", [name]
        ).fetchall()
    ]
    regime = _regime_sql(site, _boundaries(con, site))
    missing = " or ".join(f"{clean_column(r)} is null" for r in site.points)
    gap = f"case when {missing} then 2 else gap_flag end" if missing else "gap_flag"
    values = [c for c in CLEAN_COLUMNS if c not in ("tod_sin", "tod_cos", "regime", "gap_flag")]
    return f"""
        select {", ".join(values)}, tod.tod_sin, tod.tod_cos,
               {regime} as regime,
               ({gap})::tinyint as gap_flag
        from (select *, {minute} as minute_of_day from trends_15min
              where site = {sql_str(name)}) as t
        left join ({_time_of_day_sql(minutes)}) as tod using (minute_of_day)
        order by ts_utc
    """


def _time_of_day(minutes: list[int]) -> tuple[list[float], list[float]]:
    """Sine and cosine of the local time of day, 2 pi h / 24 with h = minute / 60 in hours
    (math, not numpy: the command never imports numpy; on every minute of the day the two
    give the same doubles)."""
    angles = [2 * math.pi * (m // 60 + (m % 60) / 60.0) / 24.0 for m in minutes]
    return [math.sin(a) for a in angles], [math.cos(a) for a in angles]


def _time_of_day_sql(minutes: list[int]) -> str:
    """SQL: a row (minute_of_day, tod_sin, tod_cos) per minute of the day in `minutes` (a join,
    not a CASE of a hundred arms per row); doubles from their shortest text, so exact."""
    sin, cos = _time_of_day(minutes)
    rows = ", ".join(
        f"({m}, '{s!r}'::double, '{c!r}'::double)"
        for m, s, c in zip(minutes, sin, cos, strict=True)
    )
    if not rows:
        return "select null::integer as minute_of_day, null::double as tod_sin, null::double as tod_cos"
    return f"select * from (values {rows}) as v(minute_of_day, tod_sin, tod_cos)"


def _boundaries(con: Any, site: SiteConfig) -> list[tuple[str, dt.datetime]]:
    """regimes.all_boundaries without pandas: declared starts (local midnight or time of the
    site) and recorded ones, in time order, as UTC instants."""
    from pipeline.trends.regimes import SCHEMA

    declared = []
    for r in site.regimes:
        start = r.start_date
        start = start.replace(tzinfo=site.tz) if start.tzinfo is None else start
        declared.append((r.name, start.astimezone(dt.UTC)))
    con.execute(SCHEMA)
    recorded = [
        (str(n), t.astimezone(dt.UTC))
        for n, t in con.execute(
            "select name, start_utc from regime_boundaries where site = ? order by start_utc",
            [site.site.name],
        ).fetchall()
    ]
    return sorted(declared + recorded, key=lambda x: x[1])


def _regime_sql(site: SiteConfig, boundaries: list[tuple[str, dt.datetime]]) -> str:
    """SQL: the regime in force at ts_utc ('initial' before the first boundary; of boundaries
    at the same instant the one listed last, as regimes.regime_labels)."""
    arms = " ".join(
        f"when ts_utc >= timestamptz '{start.isoformat()}' then {sql_str(name)}"
        for name, start in reversed(boundaries)
    )
    return f"case {arms} else 'initial' end" if arms else "'initial'"


@dataclass(frozen=True)
class CleanSummary:
    """What the CLI says of the clean table it wrote."""

    rows: int
    span_utc: list[str]
    gap_steps: dict[str, int]
    coverage: dict[str, float]
    roles_without_data: list[str]


def build_and_write_clean(
    con: Any, site: SiteConfig, parquet: Path | None = None
) -> tuple[CleanSummary, Path]:
    """build_clean and write_clean in DuckDB alone (no data frame: the CLI needs neither
    pandas nor pyarrow): the same rows, the parquet with the same columns, types and site key,
    and the summary that coverage_by_point and roles_without_data give."""
    name = site.site.name
    sqlmodels.run_models(con, count=False)
    _require_clean(con, site)
    con.execute(f"create or replace temp table _clean as {clean_sql(con, site)}")
    try:
        parquet = parquet or paths.clean_parquet_path(name)
        parquet.parent.mkdir(parents=True, exist_ok=True)
        key = PARQUET_SITE_KEY.decode()
        con.execute(
            f"copy (select * from _clean) to {sql_str(str(parquet))} "
            f"(format parquet, kv_metadata {{{sql_str(key)}: {sql_str(name)}}})"
        )
        con.execute(
            "create table if not exists clean_15min as "
            "select ''::varchar as site, * from _clean limit 0"
        )
        con.execute("delete from clean_15min where site = ?", [name])
        con.execute(
            "insert into clean_15min by name select ?::varchar as site, * from _clean", [name]
        )
        summary = _clean_summary(con, site)
    finally:
        con.execute("drop table if exists _clean")
    return summary, parquet


def _clean_summary(con: Any, site: SiteConfig) -> CleanSummary:
    value_cols = [ROLES[r][1] for r in ROLES if ROLES[r][1] in CLEAN_COLUMNS]
    row = con.execute(
        "select count(*), min(ts_utc), max(ts_utc), "
        + ", ".join(f"count({c})" for c in value_cols)
        + " from _clean"
    ).fetchone()
    n, t0, t1, counts = int(row[0]), row[1], row[2], dict(zip(value_cols, row[3:], strict=True))
    gaps = con.execute("select gap_flag, count(*) from _clean group by 1 order by 1").fetchall()
    return CleanSummary(
        rows=n,
        span_utc=[str(t0.astimezone(dt.UTC)), str(t1.astimezone(dt.UTC))],
        gap_steps={str(int(k)): int(v) for k, v in gaps},
        coverage={c: int(k) / n for c, k in counts.items() if k},
        roles_without_data=[r for r in site.points if not counts.get(clean_column(r))],
    )


def _why_no_data(con: Any, site: SiteConfig) -> str:
    files = con.execute(
        "select source_path, rows_in, rows_quarantined from raw_files where site = ? "
        "order by ingest_seq",
        [site.site.name],
    ).fetchall()
    if not files:
        return "no file of this site has been ingested"
    top = con.execute(
        "select reason, count(*) from quarantine where site = ? group by reason order by 2 desc",
        [site.site.name],
    ).fetchall()
    reasons = ", ".join(f"{r} {n}" for r, n in top[:3])
    listed = ", ".join(f"{Path(p).name} ({q} of {n} rows quarantined)" for p, n, q in files[:5])
    return f"nothing was kept from {listed}" + (f": {reasons}" if reasons else "")


def write_clean(con: Any, site: SiteConfig, df: pd.DataFrame, parquet: Path | None = None) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    parquet = parquet or paths.clean_parquet_path(site.site.name)
    parquet.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = {**(table.schema.metadata or {}), PARQUET_SITE_KEY: site.site.name.encode()}
    pq.write_table(table.replace_schema_metadata(meta), parquet)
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


def check_clean_site(path: Path, site: SiteConfig) -> None:
    """A clean parquet is only used with the site file of the site it was built for."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    owner = meta.get(PARQUET_SITE_KEY, b"").decode() or None
    if owner != site.site.name:
        whose = f"site {owner!r}" if owner else "no recorded site (not written by ingest)"
        raise TrendFileError(
            path,
            None,
            f"a clean table of {whose}, but the site file {site.source_path or ''} is for "
            f"{site.site.name!r}: ingest this site's raw exports instead",
        )


def load_clean(
    site: SiteConfig, files: Iterable[str | Path], database: str | Path | None = None
) -> pd.DataFrame:
    """Clean table for `files`: read directly if they are this site's clean parquet, else
    ingest them."""
    import pandas as pd

    paths_ = [Path(f) for f in files]
    if paths_ and all(f.suffix == ".parquet" for f in paths_):
        frames = [pd.read_parquet(f) for f in paths_]
        if all({"ts_utc", "zone_temp_c", "gap_flag"} <= set(fr.columns) for fr in frames):
            for f in paths_:
                check_clean_site(f, site)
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

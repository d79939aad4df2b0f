"""The DuckDB warehouse: its tables, and a connection that waits for another writer.

Tables (all carry `site`):
  raw_files    one row per distinct file content ever ingested: sha256, source, archive copy,
               and the site-file keys its samples were derived with (so a change is noticed)
  raw_trends   kept samples in SI units (a view, one row per sample): site, ingest_seq (the
               file), line, role, ts_utc, value, and next_ts: the instant of the role's next
               sample in the same file (NULL for its last), so the resampling needs no sort
               of every sample; the point of a role is in site_points (every sample is
               derived with the current site file). Stored in two tables:
    raw_records  a wide file's records, one row per line with a value column per role: the
                 shape the file has, and 5x fewer rows to write than one per sample; next_ts
                 is the next record's (every role stored here has a value in every record)
    raw_long     samples one per row: every long file's, and a wide file's sparse cells
                 (a role some of its records leave empty, with a next_ts of its own)
  quarantine   records that failed validation, with the raw text and the reason
  site_points  the site file's point map (rewritten from the site file at each ingest)

DuckDB has a single writer per file: a second process that opens the warehouse waits for it
(bounded) instead of failing on the lock.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import duckdb

from pipeline import paths
from pipeline.site.units import ROLES

SCHEMA = """
create table if not exists raw_files (
    site varchar, sha256 varchar, source_path varchar, archived_path varchar,
    ingest_seq bigint, ingested_at timestamptz, rows_in bigint, rows_kept bigint,
    rows_quarantined bigint, primary key (site, sha256));
alter table raw_files add column if not exists site_fingerprint varchar;
alter table raw_files add column if not exists site_spec varchar;
alter table raw_files add column if not exists file_mtime timestamptz;
alter table raw_files add column if not exists shape varchar;
create table if not exists raw_long (
    site varchar, ingest_seq bigint, line bigint, role varchar, ts_utc timestamptz,
    value double, next_ts timestamptz);
create table if not exists raw_records (
    site varchar, ingest_seq bigint, line bigint, ts_utc timestamptz, next_ts timestamptz,
    zone_temp double);
create table if not exists quarantine (
    site varchar, sha256 varchar, source_path varchar, line bigint, point varchar,
    raw_timestamp varchar, raw_value varchar, reason varchar);
alter table quarantine add column if not exists conflict_with varchar;
create table if not exists site_points (
    site varchar, role varchar, point varchar, unit varchar, kind varchar,
    max_hold_s bigint, max_fill_s bigint);
"""

# how long a second writer waits for the warehouse before it gives up
DEFAULT_WAIT_S = 120.0
# DuckDB's working memory during ingest; beyond it, it spills to its temp folder
DEFAULT_MEMORY_LIMIT = "256MB"


class WarehouseBusy(ValueError):
    """Another process holds the warehouse longer than we were willing to wait.

    A ValueError, like every other input problem, so each command reports it in one line."""


def ensure_schema(con: Any) -> None:
    _migrate_raw_trends(con)
    con.execute(SCHEMA)
    con.execute(raw_trends_view_sql(record_roles(con)))
    # working memory bounded (and spilled to disk past it), so memory does not grow with a file
    limit = os.environ.get("THERMOPILOT_DUCKDB_MEMORY", DEFAULT_MEMORY_LIMIT)
    con.execute(f"set memory_limit = '{limit}'")


RECORD_KEYS = ("site", "ingest_seq", "line", "ts_utc", "next_ts")


def record_roles(con: Any) -> list[str]:
    """The roles raw_records has a column for: zone_temp (every site has it, so the SQL's
    `columns(*)` over the roles always matches one) and each role some wide file stored (a
    column is added the first time a role is stored, so the record path aggregates no column
    that is all NULL)."""
    cols = [
        str(r[0])
        for r in con.execute(
            "select column_name from information_schema.columns "
            "where table_name = 'raw_records' and table_schema = current_schema() "
            "order by ordinal_position"
        ).fetchall()
    ]
    return [c for c in cols if c not in RECORD_KEYS]


def add_record_roles(con: Any, roles: list[str]) -> None:
    """Columns in raw_records for `roles` (ROLES names only), and raw_trends over them."""
    have = record_roles(con)
    new = [r for r in roles if r not in have]
    for role in new:
        if role not in ROLES:
            raise ValueError(f"not a role: {role!r}")
        con.execute(f"alter table raw_records add column {role} double")
    if new:
        con.execute(raw_trends_view_sql(have + new))


def raw_trends_view_sql(record_roles: list[str]) -> str:
    """raw_trends: raw_long, and raw_records one row per stored value; `stored_in` names the
    table a sample is in (a filter on it prunes the other table's part of the view)."""
    wide = "".join(
        f" union all select site, ingest_seq, line, '{role}' as role, ts_utc, {role} as value, "
        f"next_ts, 'raw_records' as stored_in from raw_records where {role} is not null"
        for role in record_roles
    )
    return (
        "create or replace view raw_trends as "
        "select site, ingest_seq, line, role, ts_utc, value, next_ts, 'raw_long' as stored_in "
        f"from raw_long{wide}"
    )


def _migrate_raw_trends(con: Any) -> None:
    """Warehouses from before raw_records kept raw_trends as a table of samples: drop those
    samples and mark every file for re-derivation (the archive keeps every byte), so the next
    ingest of the site derives them again into the current layout."""
    kind = con.execute(
        "select table_type from information_schema.tables where table_name = 'raw_trends'"
    ).fetchone()
    if kind is None or kind[0] == "VIEW":
        return
    con.execute("drop table raw_trends")
    tables = {
        r[0] for r in con.execute("select table_name from information_schema.tables").fetchall()
    }
    if "quarantine" in tables:
        con.execute("delete from quarantine")
    if "raw_files" in tables:
        con.execute("alter table raw_files add column if not exists site_spec varchar")
        con.execute("update raw_files set site_spec = null")


def delete_samples(con: Any, where: str, params: list[Any] | None = None) -> None:
    """Delete from both tables behind raw_trends the rows `where` (SQL over site, ingest_seq,
    line)."""
    for table in ("raw_long", "raw_records"):
        con.execute(f"delete from {table} where {where}", params or [])


def set_next_ts(con: Any, where: str = "true", params: list[Any] | None = None) -> None:
    """next_ts of the samples `where` (SQL over site, ingest_seq): the instant of the next
    sample of the same site, file and role (raw_long), or the next record of the file
    (raw_records: each of its roles has a value in every record)."""
    for table, by in (("raw_long", "site, ingest_seq, role"), ("raw_records", "site, ingest_seq")):
        con.execute(
            f"""
            update {table} set next_ts = x.n
            from (select rowid as rid,
                         lead(ts_utc) over (partition by {by} order by ts_utc, line) as n
                  from {table} where {where}) as x
            where {table}.rowid = x.rid and {table}.next_ts is distinct from x.n
            """,
            params or [],
        )


def connect(database: str | Path | None = None, wait_s: float | None = None) -> Any:
    """Open the warehouse read-write, waiting up to `wait_s` seconds for another writer."""
    path = Path(database or paths.warehouse_path())
    wait = DEFAULT_WAIT_S if wait_s is None else wait_s
    deadline = time.monotonic() + wait
    told = False
    while True:
        try:
            con = duckdb.connect(str(path))
            break
        except duckdb.IOException as e:
            if "lock" not in str(e).lower():
                raise WarehouseBusy(f"{path}: cannot open the warehouse: {_first_line(e)}") from e
            holder = _lock_holder(str(e))
            if time.monotonic() >= deadline:
                raise WarehouseBusy(
                    f"{path}: in use by another process{holder}; gave up after {wait:g} s "
                    "(run again when it has finished, or raise --wait)"
                ) from e
            if not told:
                print(f"waiting for the warehouse {path} (in use{holder})...", file=sys.stderr)
                told = True
            time.sleep(0.2)
    ensure_schema(con)
    return con


def memory_connection() -> Any:
    """A throwaway in-memory DuckDB for reading a file on its own (tests, `read_trend_file`);
    its spill folder is a temp dir, never the working directory."""
    con = duckdb.connect()
    con.execute(f"set temp_directory = '{tempfile.gettempdir()}/thermopilot-duckdb'")
    con.execute(f"set memory_limit = '{DEFAULT_MEMORY_LIMIT}'")
    return con


def _lock_holder(message: str) -> str:
    m = re.search(r"PID (\d+)", message)
    return f" (PID {m.group(1)})" if m else ""


def _first_line(e: BaseException) -> str:
    return (str(e).splitlines() or [type(e).__name__])[0]

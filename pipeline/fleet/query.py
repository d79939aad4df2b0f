"""A fleet query in DuckDB: each site keeps its own warehouse file (one writer per file), and
a read-only session ATTACHes them all, so one SQL statement sees every site."""

from __future__ import annotations

import re
from pathlib import Path

import duckdb
import pandas as pd

COVERAGE_SQL = """
select '{site}' as site,
       count(*) as clean_rows,
       min(ts_utc) as first_utc,
       max(ts_utc) as last_utc,
       avg(case when gap_flag = 0 then 1.0 else 0.0 end) as measured_share,
       avg(case when zone_temp_c is not null then 1.0 else 0.0 end) as zone_temp_coverage
from {alias}.clean_15min
"""


def _alias(i: int, site: str) -> str:
    return f"s{i}_" + re.sub(r"[^A-Za-z0-9_]", "_", site)


def fleet_coverage(warehouses: dict[str, Path]) -> pd.DataFrame:
    """One row per site with a clean table: rows, span, share of measured steps, zone-temperature
    coverage. Sites whose warehouse or clean table does not exist yet are left out."""
    present = {s: p for s, p in warehouses.items() if Path(p).is_file()}
    con = duckdb.connect()
    try:
        parts = []
        for i, (site, path) in enumerate(sorted(present.items())):
            alias = _alias(i, site)
            con.execute(f"attach '{path}' as {alias} (read_only)")
            tables = con.execute(
                "select count(*) from duckdb_tables() where database_name = ? "
                "and table_name = 'clean_15min'",
                [alias],
            ).fetchone()
            if tables and tables[0]:
                parts.append(COVERAGE_SQL.format(site=site.replace("'", "''"), alias=alias))
        if not parts:
            return pd.DataFrame(
                columns=[
                    "site",
                    "clean_rows",
                    "first_utc",
                    "last_utc",
                    "measured_share",
                    "zone_temp_coverage",
                ]
            )
        return con.execute(" union all ".join(parts) + " order by site").df()
    finally:
        con.close()

"""The fleet view: one DuckDB query over the ATTACHed site warehouses, and the fleet table."""

from __future__ import annotations

from pathlib import Path

import duckdb
import pandas as pd

from pipeline.fleet.query import fleet_coverage
from pipeline.fleet.summary import SiteResults, drift_state, fleet_png, fleet_table


def _warehouse(path: Path, rows: int, gaps: int) -> Path:
    ts = pd.date_range("2025-07-01", periods=rows, freq="15min", tz="UTC")
    df = pd.DataFrame(
        {
            "ts_utc": ts,
            "zone_temp_c": [None if i < gaps else 23.0 for i in range(rows)],
            "gap_flag": [2 if i < gaps else 0 for i in range(rows)],
        }
    )
    with duckdb.connect(str(path)) as con:
        con.register("frame", df)
        con.execute("create table clean_15min as select * from frame")
    return path


def test_one_query_reads_every_sites_warehouse(tmp_path: Path) -> None:
    a = _warehouse(tmp_path / "a.duckdb", rows=96, gaps=0)
    b = _warehouse(tmp_path / "b.duckdb", rows=200, gaps=50)
    empty = tmp_path / "c.duckdb"
    duckdb.connect(str(empty)).close()  # a site that has not ingested yet: no clean table
    got = fleet_coverage({"site-b": b, "site-a": a, "site-c": empty, "site-d": tmp_path / "no"})
    assert got["site"].tolist() == ["site-a", "site-b"]
    assert got["clean_rows"].tolist() == [96, 200]
    assert got["measured_share"].tolist() == [1.0, 0.75]
    assert got["zone_temp_coverage"].tolist() == [1.0, 0.75]
    # read-only: the warehouses stay writable by their sites afterwards
    with duckdb.connect(str(a)) as con:
        con.execute("insert into clean_15min select * from clean_15min limit 1")


def test_fleet_table_has_a_row_per_site_with_what_it_reached() -> None:
    done = SiteResults(
        site="b",
        coverage={"clean_rows": 10, "measured_share": 0.9},
        report={"mae_c": 0.3, "trv_ch": 0.0, "wrong_sign_fraction": 0.0},
        evaluation={
            "saving_fraction": 0.12,
            "agent_violation_ch_per_day": 0.02,
            "baseline_violation_ch_per_day": 0.0,
        },
        residuals={"last_ratio": 2.5, "streak_days": 3, "days_required": 3, "threshold_ratio": 2},
        controller_aliases={"candidate": "2", "production": "1"},
        pimodnn_aliases={"candidate": "2", "production": "2"},
        last_retrain_utc="2026-12-13T10:00:00+00:00",
    )
    table = fleet_table([done, SiteResults(site="a")])
    assert table["site"].tolist() == ["a", "b"]
    b = table.set_index("site").loc["b"]
    assert (b["mae_c"], b["saving_fraction"], b["controller_production"]) == (0.3, 0.12, "1")
    assert b["drift"].startswith("DRIFT: ratio 2.50")
    assert table.set_index("site").loc["a"].isna()["mae_c"] and drift_state(None) == "no residuals"
    assert fleet_png(table)[:8] == b"\x89PNG\r\n\x1a\n"

"""Two `thermopilot ingest` processes on one state: the second waits for the warehouse (DuckDB
has one writer) and both end with their data ingested; a wait that runs out is exit 2 and one
line, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import duckdb

from tests.trend_files import wide_frame, wide_site, write_wide

CLI = "import sys; from pipeline.cli import main; sys.exit(main(sys.argv[1:]))"
# holds the warehouse open (as a running ingest would) until it is told to stop
HOLDER = """
import sys, time, duckdb
con = duckdb.connect(sys.argv[1]); print("holding", flush=True); time.sleep(float(sys.argv[2]))
"""


def _ingest(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", CLI, "ingest", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _hold(warehouse: Path, seconds: float) -> subprocess.Popen[str]:
    p = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(warehouse), str(seconds)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert p.stdout is not None and p.stdout.readline().strip() == "holding"
    return p


def test_two_concurrent_ingests_both_land(tmp_path: Path, isolated_state: Path) -> None:
    site = str(wide_site(tmp_path))
    a = write_wide(tmp_path, wide_frame("2024-06-03", periods=96 * 7), name="week1.csv")
    b = write_wide(tmp_path, wide_frame("2024-06-10", periods=96 * 7), name="week2.csv")
    warehouse = isolated_state / "warehouse.duckdb"
    duckdb.connect(str(warehouse)).close()
    holder = _hold(warehouse, 1.5)  # both start while the warehouse is taken
    procs = [
        _ingest("--site", site, str(f), "--json", str(tmp_path / f"{f.stem}.json")) for f in (a, b)
    ]
    results = [p.communicate(timeout=120) for p in procs]
    holder.wait(timeout=10)
    for p, (_out, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err
        assert "Traceback" not in err and "waiting for the warehouse" in err
    with duckdb.connect(str(warehouse), read_only=True) as con:
        files = con.execute("select source_path, rows_kept from raw_files order by 1").fetchall()
        clean = con.execute("select count(*) from clean_15min").fetchone()[0]
    assert [(Path(p).name, n) for p, n in files] == [("week1.csv", 672), ("week2.csv", 672)]
    assert clean == 96 * 14  # whichever finished last built the clean table of both weeks
    assert json.loads((tmp_path / "week2.json").read_text())["rows_kept"] == 672


def test_a_wait_that_runs_out_is_one_line(tmp_path: Path, isolated_state: Path) -> None:
    site = str(wide_site(tmp_path))
    f = write_wide(tmp_path, wide_frame())
    warehouse = isolated_state / "warehouse.duckdb"
    duckdb.connect(str(warehouse)).close()
    holder = _hold(warehouse, 5)
    try:
        t0 = time.monotonic()
        p = _ingest("--site", site, str(f), "--wait", "0.5")
        out, err = p.communicate(timeout=60)
        waited = time.monotonic() - t0
    finally:
        holder.kill()
        holder.wait()
    lines = err.strip().splitlines()
    assert p.returncode == 2 and "Traceback" not in err and waited < 4.5
    assert lines[0] == f"waiting for the warehouse {warehouse} (in use (PID {holder.pid}))..."
    assert lines[1] == (
        f"thermopilot ingest: error: {warehouse}: in use by another process (PID {holder.pid}); "
        "gave up after 0.5 s (run again when it has finished, or raise --wait)"
    )

"""Two `thermopilot ingest` processes on one state: the second waits for the warehouse (DuckDB
has one writer) and both end with their data ingested; a wait that runs out is exit 2 and one
line, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import duckdb

from tests.trend_files import wide_frame, wide_site, write_wide

CLI = "import sys; from pipeline.cli import main; sys.exit(main(sys.argv[1:]))"
# holds the warehouse open (as a running ingest would) until a line arrives on its stdin: the
# test releases it only once both ingests have said they wait, so no timing is assumed (a busy
# machine can take longer to start a process than any fixed hold)
HOLDER = """
import sys, duckdb
con = duckdb.connect(sys.argv[1]); print("holding", flush=True); sys.stdin.readline()
"""


def _ingest(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", CLI, "ingest", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _hold(warehouse: Path) -> subprocess.Popen[str]:
    p = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(warehouse)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert p.stdout is not None and p.stdout.readline().strip() == "holding"
    return p


def _line_with(p: subprocess.Popen[str], text: str) -> str:
    """stderr of `p` up to and including the first line holding `text` (all of it at EOF)."""
    assert p.stderr is not None
    seen = ""
    while True:
        line = p.stderr.readline()
        seen += line
        if not line or text in line:
            return seen


def test_two_concurrent_ingests_both_land(tmp_path: Path, isolated_state: Path) -> None:
    site = str(wide_site(tmp_path))
    a = write_wide(tmp_path, wide_frame("2024-06-03", periods=96 * 7), name="week1.csv")
    b = write_wide(tmp_path, wide_frame("2024-06-10", periods=96 * 7), name="week2.csv")
    warehouse = isolated_state / "warehouse" / "test-wide.duckdb"  # the site's own file
    warehouse.parent.mkdir()
    duckdb.connect(str(warehouse)).close()
    holder = _hold(warehouse)  # both start while the warehouse is taken
    procs = [
        _ingest("--site", site, str(f), "--json", str(tmp_path / f"{f.stem}.json")) for f in (a, b)
    ]
    first = [_line_with(p, "waiting for the warehouse") for p in procs]  # both are waiting
    holder.communicate("release\n", timeout=10)
    results = [p.communicate(timeout=120) for p in procs]
    for p, seen, (_out, err) in zip(procs, first, results, strict=True):
        assert p.returncode == 0, seen + err
        assert "Traceback" not in seen + err and "waiting for the warehouse" in seen
    with duckdb.connect(str(warehouse), read_only=True) as con:
        files = con.execute("select source_path, rows_kept from raw_files order by 1").fetchall()
        clean = con.execute("select count(*) from clean_15min").fetchone()[0]
    assert [(Path(p).name, n) for p, n in files] == [("week1.csv", 672), ("week2.csv", 672)]
    assert clean == 96 * 14  # whichever finished last built the clean table of both weeks
    assert json.loads((tmp_path / "week2.json").read_text())["rows_kept"] == 672


def test_a_wait_that_runs_out_is_one_line(tmp_path: Path, isolated_state: Path) -> None:
    site = str(wide_site(tmp_path))
    f = write_wide(tmp_path, wide_frame())
    warehouse = isolated_state / "warehouse" / "test-wide.duckdb"  # the site's own file
    warehouse.parent.mkdir()
    duckdb.connect(str(warehouse)).close()
    holder = _hold(warehouse)  # held until the ingest has given up
    try:
        p = _ingest("--site", site, str(f), "--wait", "0.5")
        out, err = p.communicate(timeout=60)
    finally:
        holder.kill()
        holder.wait()
    lines = err.strip().splitlines()
    assert p.returncode == 2 and "Traceback" not in err
    assert lines[0] == f"waiting for the warehouse {warehouse} (in use (PID {holder.pid}))..."
    assert lines[1] == (
        f"thermopilot ingest: error: {warehouse}: in use by another process (PID {holder.pid}); "
        "gave up after 0.5 s (run again when it has finished, or raise --wait)"
    )

"""Ingest speed and memory on two years of 1-minute data for one zone (1.05 M lines, 6 columns).

Run: python benchmarks/bench_ingest.py [--days 730] [--keep] [--repeat 3] [--breakdown]
                                        [--bad-lines K]
Generates the export (naive local wall-clock time, so autumn's repeated hour is in it) under
benchmarks/out/ (git-ignored), then in the same run times
  - DuckDB's bare read_csv of the file (best of 3), the reference;
  - `thermopilot ingest` of the file in a fresh state folder (a separate process: the wall time
    a user sees, imports included), best of 3 as the reference, with its peak resident memory
    (the highest of the runs);
and prints lines/s, the ratio to read_csv (target <= 10x, goal 5x), the peak memory (target
<= 600 MB, goal 300 MB) and the accounting (rows in = kept + quarantined). `--breakdown` then
ingests the file once more in this process and lists where the time goes: each SQL statement
of 50 ms or more, and the Python around them. `--bad-lines K` garbles the last cell of K lines
spread over the file (a real export's few bad readings: they are quarantined, and their raw
text is read again from the file), and says how many were quarantined.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import docs_page
import duckdb
import numpy as np
import pandas as pd

OUT = Path(__file__).resolve().parent / "out"
SITE = """
[site]
name = "bench-zone"
timezone = "America/New_York"
[trends]
shape = "wide"
time_column = "Time"
time_format = "%m/%d/%Y %H:%M"
[points]
zone_temp    = { column = "ZN-T",  unit = "degF" }
outdoor_temp = { column = "OA-T",  unit = "degF" }
solar        = { column = "SOL",   unit = "W/m2" }
occupancy    = { column = "OCC",   unit = "count" }
hvac_load    = { column = "LOAD",  unit = "W" }
"""
CLI = "import sys; from pipeline.cli import main; sys.exit(main(sys.argv[1:]))"


def generate(path: Path, days: int, seed: int = 0) -> int:
    """A BMS-like wide export: one line a minute, local wall-clock time as the BMS logs it."""
    utc = pd.date_range("2023-01-01 05:00", periods=days * 24 * 60, freq="1min", tz="UTC")
    local = utc.tz_convert("America/New_York").tz_localize(None)
    rng = np.random.default_rng(seed)
    day = 2 * np.pi * np.arange(len(utc)) / 1440
    minute_of_day = local.hour * 60 + local.minute
    df = pd.DataFrame(
        {
            "Time": local.strftime("%m/%d/%Y %H:%M"),
            "ZN-T": np.round(72 + 2 * np.sin(day) + rng.normal(0, 0.1, len(utc)), 4),
            "OA-T": np.round(60 + 15 * np.sin(day - 1) + rng.normal(0, 0.5, len(utc)), 3),
            "SOL": np.round(np.clip(800 * np.sin(day - 1.57), 0, None), 2),
            "OCC": np.where((minute_of_day > 480) & (minute_of_day < 1080), 3, 0),
            "LOAD": np.round(-2000 + 500 * np.sin(day), 3),
        }
    )
    df.to_csv(path, index=False)
    return len(df) + 1


def garble(path: Path, out: Path, k: int) -> None:
    """A copy of `path` whose data lines i * n / k (i = 1..k) end in `oops` instead of a load."""
    lines = path.read_bytes().split(b"\n")
    n = len(lines) - 2  # the header, and the empty string after the last newline
    for i in range(1, k + 1):
        at = 1 + (i * n) // (k + 1)
        lines[at] = lines[at].rsplit(b",", 1)[0] + b",oops"
    out.write_bytes(b"\n".join(lines))


def bare_read_csv(path: Path) -> float:
    best = float("inf")
    for _ in range(3):
        with duckdb.connect() as con:
            t0 = time.perf_counter()
            con.execute(f"create table t as select * from read_csv('{path}')")
            best = min(best, time.perf_counter() - t0)
    return best


def timed_ingest(path: Path, work: Path) -> tuple[float, float, float, dict]:
    """Wall seconds, CPU seconds (user + system, all threads), peak RSS (MB) and the JSON
    summary of `thermopilot ingest` in a fresh state."""
    state = work / "state"
    shutil.rmtree(state, ignore_errors=True)
    site = work / "site.toml"
    site.write_text(SITE)
    summary = work / "summary.json"
    env = {**os.environ, "THERMOPILOT_STATE": str(state)}
    env.pop("THERMOPILOT_DUCKDB", None)
    argv = [
        sys.executable,
        "-c",
        CLI,
        "ingest",
        "--site",
        str(site),
        str(path),
        "--json",
        str(summary),
    ]
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"thermopilot ingest failed (exit {os.waitstatus_to_exitcode(status)})")
    cpu = usage.ru_utime + usage.ru_stime
    return seconds, cpu, usage.ru_maxrss / 1024, json.loads(summary.read_text())


class _Timed:
    """A DuckDB connection that times each statement (for --breakdown)."""

    def __init__(self, con: duckdb.DuckDBPyConnection, log: list[tuple[float, str]]) -> None:
        self._con, self._log = con, log

    def execute(self, sql: str, *params: object) -> _Timed:
        t0 = time.perf_counter()
        self._con.execute(sql, *params)
        self._log.append((time.perf_counter() - t0, " ".join(str(sql).split())))
        return self

    def __getattr__(self, name: str) -> object:
        return getattr(self._con, name)

    def __enter__(self) -> _Timed:
        return self

    def __exit__(self, *exc: object) -> None:
        self._con.close()


def breakdown(path: Path, work: Path) -> None:
    """`thermopilot ingest`'s two calls, in this process, with each statement timed."""
    os.environ["THERMOPILOT_STATE"] = str(work / "state")
    from pipeline.site.config import load_site
    from pipeline.trends import ingest
    from pipeline.trends.warehouse import connect

    site_file = work / "site.toml"
    site_file.write_text(SITE)
    site = load_site(site_file)
    log: list[tuple[float, str]] = []
    t0 = time.perf_counter()
    con = _Timed(connect(work / "warehouse.duckdb"), log)
    t1 = time.perf_counter()
    ingest.ingest_files(con, site, [path])
    t2 = time.perf_counter()
    ingest.build_and_write_clean(con, site, work / "clean.parquet")
    t3 = time.perf_counter()
    con.close()
    t4 = time.perf_counter()
    sql = sum(d for d, _ in log)
    print(
        f"breakdown (in process): connect {t1 - t0:.2f} s, ingest_files {t2 - t1:.2f} s, "
        f"build_and_write_clean {t3 - t2:.2f} s, close (checkpoint) {t4 - t3:.2f} s; "
        f"SQL {sql:.2f} s of it, Python {t3 - t0 - sql:.2f} s"
    )
    for seconds, text in log:
        if seconds >= 0.05:
            print(f"  {seconds:5.2f} s  {text[:110]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=730)
    ap.add_argument("--keep", action="store_true", help="keep the generated file for the next run")
    ap.add_argument(
        "--repeat", type=int, default=3, help="ingest runs, best taken (as read_csv's best of 3)"
    )
    ap.add_argument(
        "--breakdown", action="store_true", help="then list the time of each SQL statement"
    )
    ap.add_argument(
        "--bad-lines", type=int, default=0, metavar="K", help="garble K lines (quarantined)"
    )
    args = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    data = OUT / f"zone_1min_{args.days}d.csv"
    if not data.exists():
        t0 = time.perf_counter()
        generate(data, args.days)
        print(f"generated {data} in {time.perf_counter() - t0:.1f} s")
    clean = data
    if args.bad_lines:
        data = OUT / f"zone_1min_{args.days}d_{args.bad_lines}_bad.csv"
        garble(clean, data, args.bad_lines)
    lines = sum(1 for _ in data.open("rb"))
    size_mb = data.stat().st_size / 2**20
    reference = bare_read_csv(clean)  # (its auto-detected types refuse the garbled cells)
    # the ingest measured as the reference is: best of `--repeat` runs, each in a fresh state
    runs = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            runs.append(timed_ingest(data, Path(tmp)))
    seconds, cpu, peak_mb, summary = min(runs, key=lambda r: r[0])
    peak_mb = max(r[2] for r in runs)
    ratio = seconds / reference
    if args.repeat > 1:
        each = ", ".join(f"{r[0]:.2f}" for r in runs)
        print(
            f"thermopilot ingest runs: {each} s (best of {args.repeat} below; peak = the highest)"
        )
    adds_up = summary["rows_in"] == summary["rows_kept"] + summary["rows_quarantined"]
    print(f"file: {lines:,} lines, {size_mb:.0f} MB")
    print(f"DuckDB bare read_csv: {reference:.2f} s")
    print(
        f"thermopilot ingest:   {seconds:.2f} s = {lines / seconds:,.0f} lines/s, "
        f"{ratio:.1f}x read_csv (target <= 10x, goal 5x), peak memory {peak_mb:.0f} MB "
        "(target <= 600 MB, goal 300 MB)"
    )
    # the wall time depends on what else the machine runs; the CPU time much less
    print(
        f"thermopilot ingest CPU: {cpu:.2f} s (user + system, all threads); load average {os.getloadavg()[0]:.1f}"
    )
    print(
        f"rows in {summary['rows_in']:,} = kept {summary['rows_kept']:,} + quarantined "
        f"{summary['rows_quarantined']:,} ({'adds up' if adds_up else 'DOES NOT ADD UP'}); "
        f"reasons {summary['quarantine_reasons']}; clean rows {summary['clean_rows']:,}"
    )
    docs_page.write(
        "bench_ingest",
        "Ingest of a 1-minute export against DuckDB's bare read_csv",
        {
            "lines": lines,
            "file_mb": round(size_mb),
            "read_csv_s": round(reference, 3),
            "ingest_s (best of runs)": round(seconds, 3),
            "ratio_to_read_csv": round(ratio, 2),
            "lines_per_s": round(lines / seconds),
            "peak_memory_mb": round(peak_mb),
            "ingest_cpu_s": round(cpu, 2),
            "rows_in": summary["rows_in"],
            "rows_kept": summary["rows_kept"],
            "rows_quarantined": summary["rows_quarantined"],
            "repeat": args.repeat,
        },
        "Targets: <= 10x read_csv (goal 5x), peak memory <= 600 MB (goal 300 MB).",
    )
    if args.breakdown:
        with tempfile.TemporaryDirectory() as tmp:
            breakdown(data, Path(tmp))
    if args.bad_lines:
        data.unlink()
    if not args.keep:
        clean.unlink()


if __name__ == "__main__":
    main()

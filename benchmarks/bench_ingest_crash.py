"""kill -9 of `thermopilot ingest` at random moments of a 1 M-line export, and the recovery.

Run: python benchmarks/bench_ingest_crash.py [--kills 20] [--days 695] [--seed 0] [--json PATH]

The export (one line a minute, bench_ingest's generator: 695 days = 1.0 M lines) is ingested
once without a kill: the reference. Then, `--kills` times, each in a fresh state folder:
`thermopilot ingest` is started and killed with SIGKILL after a random share of the
reference's wall time (uniform, seeded), and the same command is run again to the end. After
each recovery it checks, from the warehouse and the archive themselves:
  - the archived copy's bytes hash to the sha256 that raw_files records, and equal the export;
  - rows_in is the export's own line count (minus the header), and rows_in = kept + quarantined;
  - no snapshot (.part-*) is left in the archive;
  - clean_15min is identical (every value) to the reference's.
Prints one line per kill (where it fell: before the archive was written, or after) and a
summary; exits 1 if any check failed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import docs_page
import duckdb
import pandas as pd
from bench_ingest import CLI, OUT, SITE, generate


def run_ingest(path: Path, state: Path, site: Path, kill_after: float | None = None) -> float:
    env = {**os.environ, "THERMOPILOT_STATE": str(state)}
    env.pop("THERMOPILOT_DUCKDB", None)
    argv = [sys.executable, "-c", CLI, "ingest", "--site", str(site), str(path)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if kill_after is None:
        _, err = proc.communicate(timeout=600)
        if proc.returncode != 0:
            raise SystemExit(f"ingest failed: {err.decode()[-500:]}")
        return time.perf_counter() - t0
    try:
        proc.wait(timeout=kill_after)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    return time.perf_counter() - t0


def moment(state: Path) -> str:
    """Where the kill fell, from what it left behind."""
    archive = state / "raw" / "bench-zone"
    names = sorted(p.name for p in archive.glob("*")) if archive.exists() else []
    if not names:
        return "1 before the snapshot"
    if all(n.startswith(".part") for n in names):
        return "2 snapshot started, not archived"
    try:
        with duckdb.connect(str(state / "warehouse" / "bench-zone.duckdb"), read_only=True) as c:
            n = c.execute("select count(*) from raw_files").fetchone()[0]
    except duckdb.Error:
        n = 0
    return "4 committed" if n else "3 archived, not committed"


def check(state: Path, export: Path, lines: int, reference: pd.DataFrame) -> list[str]:
    problems = []
    archive = state / "raw" / "bench-zone"
    with duckdb.connect(str(state / "warehouse" / "bench-zone.duckdb"), read_only=True) as con:
        rows = con.execute(
            "select archived_path, sha256, rows_in, rows_kept, rows_quarantined from raw_files"
        ).fetchall()
    if len(rows) != 1:
        return [f"raw_files has {len(rows)} rows, expected 1"]
    archived, sha, rows_in, kept, quarantined = rows[0]
    data = Path(archived).read_bytes()
    if hashlib.sha256(data).hexdigest() != sha:
        problems.append("the archived copy does not hash to the recorded sha256")
    if data != export.read_bytes():
        problems.append("the archived copy differs from the export")
    if rows_in != lines - 1:
        problems.append(f"rows_in {rows_in} != the export's {lines - 1} data lines")
    if rows_in != kept + quarantined:
        problems.append(f"rows_in {rows_in} != kept {kept} + quarantined {quarantined}")
    parts = list(archive.glob(".part-*"))
    if parts:
        problems.append(f"snapshots left: {[p.name for p in parts]}")
    clean = pd.read_parquet(state / "clean" / "bench-zone" / "clean_15min.parquet")
    if not clean.equals(reference):
        problems.append("clean_15min differs from the run without a kill")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--days", type=int, default=695)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    work = OUT / "crash"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    export, site = work / "export.csv", work / "site.toml"
    site.write_text(SITE)
    lines = generate(export, args.days, args.seed)
    print(f"export: {lines:,} lines ({export.stat().st_size / 2**20:.0f} MiB)")
    ref_state = work / "reference"
    ref_s = run_ingest(export, ref_state, site)
    reference = pd.read_parquet(ref_state / "clean" / "bench-zone" / "clean_15min.parquet")
    print(f"reference ingest: {ref_s:.1f} s, clean_15min {len(reference):,} rows")
    rng = random.Random(args.seed)
    runs, failed = [], 0
    for k in range(args.kills):
        state = work / f"kill{k:02d}"
        at = rng.uniform(0.0, 1.0) * ref_s
        run_ingest(export, state, site, kill_after=at)
        where = moment(state)
        recover_s = run_ingest(export, state, site)
        problems = check(state, export, lines, reference)
        failed += bool(problems)
        runs.append({"kill_at_s": round(at, 2), "where": where, "recovery_s": round(recover_s, 1),
                     "problems": problems})  # fmt: skip
        print(f"kill {k + 1:2d} at {at:5.1f} s ({where}): recovered in {recover_s:.1f} s, "
              + ("ok" if not problems else "; ".join(problems)))  # fmt: skip
        shutil.rmtree(state, ignore_errors=True)
    summary = {
        "lines": lines,
        "kills": args.kills,
        "reference_ingest_s": round(ref_s, 1),
        "recovered_identical": args.kills - failed,
        "failed": failed,
        "where": {
            w: sum(r["where"] == w for r in runs) for w in sorted({r["where"] for r in runs})
        },
    }
    print(json.dumps(summary, indent=1))
    if args.json:
        args.json.write_text(json.dumps({**summary, "runs": runs}, indent=1))
    docs_page.write(
        "ingest_crash",
        "kill -9 of an ingest, and the recovery",
        summary,
        "Each kill in a fresh state, at a random share of the reference's wall time; after the "
        "same command runs again, the archive hashes to raw_files' sha256, rows add up to the "
        "export's own line count, and clean_15min equals the run without a kill.",
    )
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

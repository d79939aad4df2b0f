"""`thermopilot ingest --site SITE.toml FILE... [--json PATH] [--reprocess] [--wait S]`:
raw exports -> clean 15-minute table."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pipeline.cli.outputs import write_json


def _seconds(text: str) -> float:
    from pipeline.cli import positive_float

    return 0.0 if text.strip() in ("0", "0.0") else positive_float(text)


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "ingest", help="ingest raw trend exports and build the clean 15-minute table"
    )
    p.add_argument("--site", required=True, type=Path, help="site file (TOML)")
    p.add_argument(
        "files", nargs="+", type=Path, metavar="FILE", help="raw exports (CSV or parquet)"
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON here")
    p.add_argument(
        "--warehouse",
        type=Path,
        help="DuckDB file (default: the site's own, state/warehouse/SITE.duckdb)",
    )
    p.add_argument("--out", type=Path, help="clean parquet path (default: state/clean/SITE/)")
    p.add_argument(
        "--reprocess",
        action="store_true",
        help="derive every archived file of the site again (a changed site file does this "
        "by itself)",
    )
    p.add_argument(
        "--wait",
        type=_seconds,
        metavar="SECONDS",
        help="how long to wait for another process that holds the warehouse (default 120)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import UsageError
    from pipeline.paths import warehouse_path
    from pipeline.site.config import load_site
    from pipeline.trends import ingest

    site = load_site(args.site)
    try:
        con = ingest.connect(args.warehouse or warehouse_path(site.site.name), wait_s=args.wait)
    except ingest.WarehouseBusy as e:  # another writer kept it longer than we would wait
        raise UsageError(str(e)) from e
    with con:
        summary = ingest.ingest_files(con, site, args.files, reprocess=args.reprocess)
        try:  # in DuckDB alone: the command never imports pandas (start-up time)
            clean, parquet = ingest.build_and_write_clean(con, site, args.out)
        except ValueError as e:  # no clean row: name the files that were given
            raise UsageError(f"{', '.join(map(str, args.files))}: {e}") from e
    out: dict[str, Any] = summary.as_dict()
    out |= {
        "clean_rows": clean.rows,
        "clean_parquet": str(parquet),
        "clean_span_utc": clean.span_utc,
        "gap_steps": clean.gap_steps,
        "coverage": clean.coverage,
        "roles_without_data": clean.roles_without_data,
    }
    _print_summary(summary, out, parquet)
    if args.json:
        write_json(args.json, out)
    return 0


def _print_summary(summary: Any, out: dict[str, Any], parquet: Path) -> None:
    if summary.site_file_changed:
        n = sum(f.rederived for f in summary.files)
        print(f"site file changed ({summary.site_file_changed}): re-derived {n} archived file(s)")
    for f in summary.files:
        if f.skipped:
            state = "already ingested (same content), skipped"
        else:
            again = " (re-derived from the archive)" if f.rederived else ""
            state = (
                f"{f.rows_in} rows in, {f.rows_kept} kept, {f.rows_quarantined} quarantined{again}"
            )
        print(f"{f.path}: {state}")
        for reason, n in f.quarantine_reasons.items():
            print(f"    quarantined {n:>6}  {reason}")
        if f.missing_points:
            print(f"    no data for {', '.join(f.missing_points)} in this file")
    conflicts = summary.conflicts
    for b in conflicts.get("between", []):
        kept = f"kept {b['kept']}" if b["kept"] else "quarantined both"
        print(
            f"conflict: {b['readings']} reading(s) differ between {b['files'][0]} and "
            f"{b['files'][1]}: {kept} (on_conflict = {conflicts['on_conflict']!r})"
        )
    for role in out["roles_without_data"]:
        print(f"{role}: no reading in any file: every step is a gap (gap_flag 2)")
    span = out["clean_span_utc"]
    print(f"clean_15min: {out['clean_rows']} rows, {span[0]} .. {span[1]} -> {parquet}")

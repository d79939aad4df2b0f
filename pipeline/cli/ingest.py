"""`thermopilot ingest --site SITE.toml FILE... [--json PATH]`: raw exports -> clean 15-minute table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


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
        "--warehouse", type=Path, help="DuckDB file (default: the project's state folder)"
    )
    p.add_argument("--out", type=Path, help="clean parquet path (default: state/clean/SITE/)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import UsageError
    from pipeline.site.config import load_site
    from pipeline.trends import ingest

    site = load_site(args.site)
    with ingest.connect(args.warehouse) as con:
        summary = ingest.ingest_files(con, site, args.files)
        try:
            clean = ingest.build_clean(con, site)
        except ValueError as e:  # no clean row: name the files that were given
            raise UsageError(f"{', '.join(map(str, args.files))}: {e}") from e
        parquet = ingest.write_clean(con, site, clean, args.out)
    out: dict[str, Any] = summary.as_dict()
    out |= {
        "clean_rows": len(clean),
        "clean_parquet": str(parquet),
        "clean_span_utc": [str(clean["ts_utc"].min()), str(clean["ts_utc"].max())],
        "gap_steps": {
            str(k): int(v) for k, v in clean["gap_flag"].value_counts().sort_index().items()
        },
        "coverage": ingest.coverage_by_point(clean),
    }
    for f in summary.files:
        state = (
            "already ingested (same content), skipped"
            if f.skipped
            else (f"{f.rows_in} rows in, {f.rows_kept} kept, {f.rows_quarantined} quarantined")
        )
        print(f"{f.path}: {state}")
        for reason, n in f.quarantine_reasons.items():
            print(f"    quarantined {n:>6}  {reason}")
    print(
        f"clean_15min: {len(clean)} rows, {out['clean_span_utc'][0]} .. {out['clean_span_utc'][1]} -> {parquet}"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2, default=str))
    return 0

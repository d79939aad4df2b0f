"""`thermopilot serve --bundle DIR --site FILE [--steps N] [--dry-run] [--log PATH]`: the
controller bundle supervising the site's BMS over BACnet/IP (`pipeline/bms/serve.py`).

Exit 0 after --steps, SIGTERM or Ctrl-C (every command relinquished first); 2 for bad input
(a site without [bacnet], a bundle that cannot load, a unit the device contradicts, a second
serve on the same device), one line naming it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pipeline.cli import bounded_int
from pipeline.cli.outputs import write_json

STEPS = bounded_int(1, 10**9)  # a step is 15 min: 10**9 of them is forever


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "serve",
        help="run a controller bundle against the site's BMS over BACnet/IP",
        description="Each 15-minute step of the device's clock: read the site's points, let "
        "the bundle decide, write its three commands at the site's priority and the "
        "heartbeat. Relinquishes (writes NULL) on shutdown, after failed reads, after a long "
        "fallback and when the bundle cannot load. Every step goes to the decision log and, "
        "as trend exports, to the site's landing folder.",
    )
    p.add_argument("--bundle", required=True, type=Path, help="controller bundle folder")
    p.add_argument("--site", required=True, type=Path, help="site file with a [bacnet] table")
    p.add_argument(
        "--steps",
        type=STEPS,
        metavar="N",
        help="stop after N steps (default: run until stopped)",
    )
    p.add_argument("--dry-run", action="store_true", help="read and decide, but write nothing")
    p.add_argument(
        "--log",
        type=Path,
        metavar="PATH",
        help="the decision log, DuckDB (default state/serve/SITE/decisions.duckdb)",
    )
    p.add_argument(
        "--no-export",
        action="store_true",
        help="do not export the decision log as trends into the site's landing folder",
    )
    p.add_argument(
        "--export-every",
        type=STEPS,
        default=96,
        metavar="N",
        help="steps between trend exports (default 96, a day)",
    )
    p.add_argument("--quiet", action="store_true", help="no line per step")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pipeline import paths
    from pipeline.bms.serve import ServeError, ServeOptions, bacnet_of, serve_bundle
    from pipeline.cli import UsageError
    from pipeline.deploy.runtime import BundleError
    from pipeline.site.config import load_site

    site = load_site(args.site)
    try:
        bacnet_of(site)
    except ServeError as e:
        raise UsageError(str(e)) from e
    name = site.site.name
    serve_dir = paths.state_dir() / "serve"
    log = args.log or serve_dir / name / "decisions.duckdb"
    options = ServeOptions(
        steps=args.steps,
        dry_run=args.dry_run,
        export_every=args.export_every,
        landing=None if args.no_export or args.dry_run else paths.site_landing_dir(name),
        out=None if args.quiet else sys.stdout,
    )
    try:
        summary = serve_bundle(args.bundle, site, log, options, serve_dir)
    except (ServeError, BundleError) as e:
        raise UsageError(str(e)) from e
    print(
        f"serve: {summary['steps']} step(s), decided by {summary['decided_by']}, p50 "
        f"{summary['step_p50_ms']} ms, p99 {summary['step_p99_ms']} ms; {summary['stopped']}; "
        f"log {summary['log']}"
    )
    if args.json:
        write_json(args.json, summary)
        print(f"wrote {args.json}")
    return 0

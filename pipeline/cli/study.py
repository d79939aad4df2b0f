"""`thermopilot study`: the paper's ablation — five variants x training sizes x seeds, rule importance."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pipeline.cli import whole_days
from pipeline.cli.outputs import write_json


def _int_list(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError as e:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated whole days, got {text!r}"
        ) from e
    if not values or min(values) <= 0:
        raise argparse.ArgumentTypeError(f"expected positive days, got {text!r}")
    return values


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "study", help="value of each physical prior: variants x training sizes x seeds"
    )
    p.add_argument("--site", required=True, type=Path, help="site file (TOML)")
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        type=Path,
        metavar="FILE",
        help="raw exports or a clean_15min parquet",
    )
    p.add_argument("--train-days", required=True, type=_int_list, help="e.g. 7,14,30")
    p.add_argument("--val-days", required=True, type=whole_days)
    p.add_argument("--test-days", required=True, type=whole_days)
    p.add_argument("--seeds", required=True, type=int, help="number of seeds (0..N-1)")
    p.add_argument(
        "--variants",
        type=lambda s: tuple(v.strip() for v in s.split(",") if v.strip()),
        help="comma-separated (default: all five)",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="every run and the RI table as JSON")
    p.add_argument("--report", type=Path, metavar="DIR", help="write study.md and figures here")
    p.add_argument("--workers", type=int, default=2, help="parallel training processes (default 2)")
    p.add_argument("--epochs", type=int, help="cap on training epochs (default: early stopping)")
    p.add_argument("--cache", type=Path, help="cell cache folder (default: state/study/SITE)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pipeline import paths
    from pipeline.cli import UsageError
    from pipeline.datasets import clean_from_files
    from pipeline.site.config import load_site
    from pipeline.study.report import write_report
    from pipeline.study.runner import STUDY_VARIANTS, StudyGrid, run_study

    site = load_site(args.site)
    try:
        grid = StudyGrid(
            train_days=args.train_days,
            val_days=args.val_days,
            test_days=args.test_days,
            seeds=args.seeds,
            variants=args.variants or STUDY_VARIANTS,
            epochs=args.epochs,
            workers=args.workers,
        )
    except ValueError as e:
        raise UsageError(str(e)) from e
    try:
        clean = clean_from_files(site, args.data)  # exactly these files
    except ValueError as e:  # e.g. no row of the files survived ingestion
        raise UsageError(f"{', '.join(map(str, args.data))}: {e}") from e
    cache = args.cache or paths.state_dir() / "study" / site.site.name

    def progress(message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    try:
        result = run_study(clean, grid, cache, site.model.load_levels_kw, progress=progress)
    except ValueError as e:  # the spans do not fit the data
        raise UsageError(str(e)) from e
    out = result.as_dict()
    if args.report:
        rep = write_report(out, args.report, f"Value of prior knowledge — {site.site.name}")
        out["report"] = rep["markdown_path"]
        out["findings"] = rep["findings"]
        print(rep["summary"].to_string(index=False))
        for f in rep["findings"]:
            print(f"- {f['claim']} -> {f['verdict']}: {f['evidence']}")
        print(f"report: {rep['markdown_path']}")
    if args.json:
        write_json(args.json, out)
    print(f"{len(result.runs)} runs ({result.cached} from cache) in {result.seconds:.0f} s")
    return 0

"""The prior-value study on a year of the virtual site: training sizes up to 300 days.

Run: python benchmarks/bench_prior_value_year.py [--seeds N] [--train-days 7,30,90,180,300]
     [--max-train-windows 4096] [--workers 2] [--report docs/study_virtual_year]

One year (2025) of the EnergyPlus office under the baseline with excitation and without a
regime change is simulated, written as BMS trends, ingested and cleaned like any site's
data; then the five variants are trained over the grid on one fixed test span (the 15 days
after 300 + 7 days). Long spans train on a fresh random subset of windows each epoch
(--max-train-windows), which keeps a 300-day run to minutes. Prints the seconds of every
stage and writes the report with its figures. Cells are cached in the state folder, so
an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import re
import tempfile
import time
from pathlib import Path

import docs_page

from pipeline import paths
from pipeline.site.config import load_site
from pipeline.study.report import write_report
from pipeline.study.runner import StudyGrid, run_study
from pipeline.trends import ingest
from pipeline.virtual_site.simulate import simulate_site


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--train-days", default="7,30,90,180,300")
    ap.add_argument("--max-train-windows", type=int, default=4096)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument(
        "--report", type=Path, default=paths.PROJECT_ROOT / "docs" / "study_virtual_year"
    )
    args = ap.parse_args()
    sizes = tuple(int(d) for d in args.train_days.split(","))

    work = paths.state_dir() / "bench_prior_value_year"
    work.mkdir(parents=True, exist_ok=True)
    # the virtual site's own file, without its declared regime change: one regime all year
    text = (paths.PROJECT_ROOT / "sites" / "virtual_office.toml").read_text()
    text = re.sub(r"\[\[regimes\]\]\nname = \"heat_lamps\"\nstart = \"[0-9-]+\"\n", "", text)
    site_file = work / "virtual_office_year.toml"
    site_file.write_text(text)
    site = load_site(site_file)

    t0 = time.perf_counter()
    parquet = work / "clean_15min.parquet"
    if not parquet.exists():
        with tempfile.TemporaryDirectory() as tmp:
            sim = simulate_site(
                days=365, regime_change=None, out_dir=tmp, start=dt.date(2025, 1, 1)
            )
            t1 = time.perf_counter()
            print(f"simulate 365 days + trend logs: {t1 - t0:.1f} s, {sim.rows} trend rows")
            with ingest.connect(work / "warehouse.duckdb") as con:
                summary = ingest.ingest_files(con, site, sim.files)
                clean = ingest.build_clean(con, site)
            clean.to_parquet(parquet, index=False)
            print(
                f"ingest + clean: {time.perf_counter() - t1:.1f} s, {summary.rows_in} rows in, "
                f"{summary.rows_quarantined} quarantined, {len(clean)} clean steps"
            )
    import pandas as pd

    clean = pd.read_parquet(parquet)
    grid = StudyGrid(
        train_days=sizes,
        val_days=7,
        test_days=15,
        seeds=args.seeds,
        epochs=args.epochs,
        workers=args.workers,
        max_train_windows=args.max_train_windows,
    )
    t2 = time.perf_counter()
    result = run_study(clean, grid, work / "cells", site.model.load_levels_kw)
    runs = result.runs
    print(f"study: {len(runs)} runs ({result.cached} cached) in {time.perf_counter() - t2:.0f} s")
    for r in runs:
        print(
            f"  {r['variant']:<8} {r['train_days']:>3} d seed {r['seed']}: MAE {r['mae_c']:.3f} °C  "
            f"TRV {r['trv_ch']:.4g} °C·h  wrong sign {r['wrong_sign_fraction']:.3%}  "
            f"{r['epochs']} epochs {r['train_seconds']:.0f} s"
        )
    rep = write_report(
        result.as_dict(), args.report, "Value of prior knowledge — virtual office, a year (2025)"
    )
    for f in rep["findings"]:
        print(f"- {f['claim']} -> {f['verdict']}: {f['evidence']}")
    print(f"report: {rep['markdown_path']}")
    docs_page.write(
        "bench_prior_value_year",
        "The prior-value study on a year of the virtual site",
        {"runs": len(runs), "cached": result.cached, "report": str(rep["markdown_path"])},
        "The study's figures and findings: [the study page](../study_virtual_year/study.md).",
    )


if __name__ == "__main__":
    main()

"""Ingest group: raw exports in the site's landing folder -> raw tables -> SQL -> clean_15min."""

from pathlib import Path
from typing import Any

import dagster as dg
import numpy as np
import pandas as pd

from pipeline import paths, plots
from pipeline.constants import STEP_SECONDS, STEPS_PER_DAY
from pipeline.defs.handoff import clean_frame
from pipeline.defs.partitions import SITES, WAREHOUSE_OP
from pipeline.defs.resources import WarehouseResource
from pipeline.defs.site_resource import SiteResource
from pipeline.site.units import clean_column
from pipeline.trends import ingest
from pipeline.trends.clean_table import CleanTable
from pipeline.trends.plots import clean_overview_png

RAW_SUFFIXES = {".csv", ".txt", ".tsv", ".parquet"}


class RawTrendsConfig(dg.Config):
    """`reprocess`: derive every archived file of the site again (a changed site file does so
    by itself; this is `thermopilot ingest --reprocess`)."""

    reprocess: bool = False


@dg.multi_asset(
    specs=[
        dg.AssetSpec(
            "raw_trends",
            group_name="ingest",
            deps=["virtual_site_trends"],
            description="Kept samples of every raw export in the site's landing folder (SI units, "
            "with file and line); rejected records go to the `quarantine` table with a reason.",
            kinds={"duckdb"},
        ),
        dg.AssetSpec(
            "raw_records",
            group_name="ingest",
            deps=["virtual_site_trends"],
            description="A wide file's kept records as it has them, one row per line with a value "
            "column per role (SI units): the table behind raw_trends' wide samples, which the "
            "resampling bins a record at a time.",
            kinds={"duckdb"},
        ),
        dg.AssetSpec(
            "site_points",
            group_name="ingest",
            description="The site file's point map: role, BMS point, unit, sample kind, hold and fill limits.",
            kinds={"duckdb"},
        ),
    ],
    partitions_def=SITES,
    pool="warehouse",
    op_tags=WAREHOUSE_OP,
)
def raw_trends(
    context: dg.AssetExecutionContext,
    config: RawTrendsConfig,
    duckdb: WarehouseResource,
    site: SiteResource,
):
    cfg = site.load(context.partition_key)
    landing = paths.site_landing_dir(cfg.site.name)
    files = sorted(
        p for p in landing.rglob("*") if p.is_file() and p.suffix.lower() in RAW_SUFFIXES
    )
    if not files:
        raise dg.Failure(f"no raw exports in {landing} (expected CSV or parquet files)")
    with duckdb.get_connection(cfg.site.name) as con:
        summary = ingest.ingest_files(con, cfg, files, reprocess=config.reprocess)
        totals = con.execute(
            "select count(*), min(ts_utc), max(ts_utc) from raw_trends where site = ?",
            [cfg.site.name],
        ).fetchone()
        records = con.execute(
            "select count(*), count(distinct ingest_seq) from raw_records where site = ?",
            [cfg.site.name],
        ).fetchone()
        n_points = con.execute(
            "select count(*) from site_points where site = ?", [cfg.site.name]
        ).fetchone()
    new = [f for f in summary.files if not f.skipped and not f.rederived]
    rederived = [f for f in summary.files if f.rederived]
    context.log.info(
        f"{len(new)} new file(s), {len(rederived)} re-derived, "
        f"{sum(f.skipped for f in summary.files)} already ingested (same content)"
    )
    if summary.site_file_changed:
        context.log.warning(
            f"site file changed ({summary.site_file_changed}): re-derived {len(rederived)} "
            "archived file(s)"
        )
    if summary.rows_in != summary.rows_kept + summary.rows_quarantined:  # the no-loss invariant
        raise dg.Failure(
            f"rows in {summary.rows_in} != kept {summary.rows_kept} + quarantined {summary.rows_quarantined}"
        )
    files_table = pd.DataFrame(
        [
            {
                "file": f.path.rsplit("/", 1)[-1],
                "new": not f.skipped and not f.rederived,
                "rederived": f.rederived,
                "rows_in": f.rows_in,
                "kept": f.rows_kept,
                "quarantined": f.rows_quarantined,
            }
            for f in summary.files
        ]
    )
    yield dg.MaterializeResult(
        asset_key="raw_trends",
        metadata={
            "rows_in": summary.rows_in,
            "rows_kept": summary.rows_kept,
            "rows_quarantined": summary.rows_quarantined,
            "quarantine_reasons": dg.MetadataValue.json(summary.quarantine_reasons),
            "files": dg.MetadataValue.md(files_table.to_markdown(index=False)),
            "samples_total": int(totals[0] if totals else 0),
            "span_utc": f"{totals[1]} .. {totals[2]}" if totals else "",
            "landing": dg.MetadataValue.path(str(landing)),
            "site_file_changed": summary.site_file_changed or "",
            "conflicts": dg.MetadataValue.json(summary.conflicts),
        },
    )
    yield dg.MaterializeResult(
        asset_key="raw_records",
        metadata={
            "records": int(records[0]) if records else 0,
            "wide_files": int(records[1]) if records else 0,
        },
    )
    yield dg.MaterializeResult(
        asset_key="site_points",
        metadata={
            "points": int(n_points[0]) if n_points else 0,
            "site_file": str(site.path(cfg.site.name)),
        },
    )


def _clean_metadata(df: pd.DataFrame, parquet: Path) -> dict[str, Any]:
    span_days = (df["ts_utc"].iloc[-1] - df["ts_utc"].iloc[0]).total_seconds() / 86400
    span_days += 1 / STEPS_PER_DAY
    coverage = ingest.coverage_by_point(df)
    regimes = df.groupby("regime", sort=False)["ts_utc"].agg(["min", "max", "count"]).reset_index()
    gap_steps = {str(k): int(v) for k, v in df["gap_flag"].value_counts().sort_index().items()}
    return {
        "dagster/row_count": len(df),
        "span_utc": f"{df['ts_utc'].iloc[0]} .. {df['ts_utc'].iloc[-1]}",
        "span_days": round(span_days, 2),
        "gap_steps": dg.MetadataValue.json(gap_steps),
        "coverage": dg.MetadataValue.json({k: round(v, 4) for k, v in coverage.items()}),
        "regimes": dg.MetadataValue.md(regimes.to_markdown(index=False)),
        "parquet": dg.MetadataValue.path(str(parquet)),
        "plot": dg.MetadataValue.md(plots.markdown_image(clean_overview_png(df), "clean_15min")),
    }


@dg.asset(
    group_name="ingest",
    deps=["trends_15min"],
    kinds={"duckdb", "parquet"},
    partitions_def=SITES,
    pool="warehouse",
    op_tags=WAREHOUSE_OP,
    description="One row per 15 minutes, SI units, UTC with local time of day, regime, gap flag "
    "(0 measured, 1 short gap filled, 2 long gap left open). DuckDB table and parquet; hands on "
    "a reference (path + sha256) that pins these exact rows for the model chain.",
)
def clean_15min(
    context: dg.AssetExecutionContext, duckdb: WarehouseResource, site: SiteResource
) -> dg.Output[CleanTable]:
    cfg = site.load(context.partition_key)
    with duckdb.get_connection(cfg.site.name) as con:
        df = ingest.build_clean(con, cfg, run_sql=False)
        parquet = ingest.write_clean(con, cfg, df)
    context.log.info(f"clean_15min: {len(df)} rows -> {parquet}")
    metadata = _clean_metadata(df, parquet)
    # a mapped point no file had a reading of: every step is a gap (gap_flag 2)
    metadata["roles_without_data"] = dg.MetadataValue.json(ingest.roles_without_data(df, cfg))
    return dg.Output(CleanTable.of(cfg.site.name, parquet, df), metadata=metadata)


@dg.asset_check(
    asset=clean_15min, blocking=True, description="Timestamps unique and exactly 15 minutes apart."
)
def clean_15min_regular(clean_15min: CleanTable) -> dg.AssetCheckResult:
    df = clean_frame(clean_15min)
    steps = pd.to_datetime(df["ts_utc"], utc=True).diff().dropna().dt.total_seconds()
    dup = int(df["ts_utc"].duplicated().sum())
    irregular = int((steps != STEP_SECONDS).sum())
    return dg.AssetCheckResult(
        passed=dup == 0 and irregular == 0 and len(df) > 0,
        metadata={"rows": len(df), "duplicate_timestamps": dup, "irregular_steps": irregular},
    )


@dg.asset_check(
    asset=clean_15min, blocking=True, description="Every value within its role's plausible range."
)
def clean_15min_ranges(clean_15min: CleanTable, site: SiteResource) -> dg.AssetCheckResult:
    df = clean_frame(clean_15min)
    cfg = site.load(clean_15min.site)
    bad: dict[str, int] = {}
    for role in cfg.points:
        col = clean_column(role)
        lo, hi = cfg.plausible_range(role)
        if col in df:
            v = df[col].dropna()
            bad[col] = int(((v < lo) | (v > hi) | ~np.isfinite(v)).sum())
    return dg.AssetCheckResult(
        passed=sum(bad.values()) == 0, metadata={"out_of_range": dg.MetadataValue.json(bad)}
    )


@dg.asset_check(
    asset=clean_15min,
    description="Share of steps with a value, per point, above the site's minimum.",
)
def clean_15min_coverage(clean_15min: CleanTable, site: SiteResource) -> dg.AssetCheckResult:
    df = clean_frame(clean_15min)
    cfg = site.load(clean_15min.site)
    coverage = {k: round(v, 4) for k, v in ingest.coverage_by_point(df).items()}
    low = {k: v for k, v in coverage.items() if v < cfg.cleaning.min_coverage}
    return dg.AssetCheckResult(
        passed=not low,
        severity=dg.AssetCheckSeverity.WARN,
        metadata={
            "min_coverage": cfg.cleaning.min_coverage,
            "below": dg.MetadataValue.json(low),
            "coverage": dg.MetadataValue.json(coverage),
        },
    )


CLEAN_CHECKS = [clean_15min_regular, clean_15min_ranges, clean_15min_coverage]

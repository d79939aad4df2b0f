"""Fleet group: fleet_summary reads every site partition's results (not partitioned itself),
and fleet_job runs one site's whole chain on the multiprocess executor, so the instance's run
queue can run several sites side by side (config/dagster-fleet.yaml)."""

import datetime as dt
from pathlib import Path
from typing import Any

import dagster as dg
import yaml

from pipeline import paths, plots
from pipeline.defs.io_manager import JsonIOManager
from pipeline.defs.partitions import SITES
from pipeline.defs.resources import MlflowResource, WarehouseResource

# the executor's settings are the tested file, not a copy of it
MULTIPROCESS = yaml.safe_load(
    (paths.PROJECT_ROOT / "config" / "executors" / "multiprocess.yaml").read_text()
)["execution"]["config"]
SITE_RESULTS = ("consistency_report", "controller_evaluation", "model_residuals")


def _value(io: JsonIOManager, key: str, site: str) -> Any:
    if not io.has(dg.AssetKey(key), site):
        return None
    v = io.value(dg.AssetKey(key), site)
    return v if isinstance(v, dict) else v.to_dict()


def _last_materialised(instance: dg.DagsterInstance, key: str, site: str) -> str | None:
    records = instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=dg.AssetKey(key), asset_partitions=[site]), limit=1
    ).records
    if not records:
        return None
    return dt.datetime.fromtimestamp(records[0].timestamp, dt.UTC).isoformat(timespec="seconds")


@dg.asset(
    group_name="fleet",
    deps=[*SITE_RESULTS, "clean_15min", "deployable_controller"],
    kinds={"duckdb", "mlflow"},
    description="Every site side by side: clean coverage (one DuckDB query over the ATTACHed "
    "site warehouses), test MAE, TRV, wrong sign, closed-loop saving and violation, registry "
    "aliases, last retrain and drift state; a table and a plot.",
)
def fleet_summary(
    context: dg.AssetExecutionContext, duckdb: WarehouseResource, mlflow: MlflowResource
) -> dg.MaterializeResult:
    from pipeline.deploy import registry
    from pipeline.fleet.query import fleet_coverage
    from pipeline.fleet.summary import SiteResults, fleet_png, fleet_table

    sites = sorted(context.instance.get_dynamic_partitions(SITES.name or "sites"))
    warehouses = {s: Path(duckdb.path(s)) for s in sites}
    coverage: dict[str, Any] = {
        str(k): v for k, v in fleet_coverage(warehouses).set_index("site").to_dict("index").items()
    }
    io, client = JsonIOManager(), mlflow.client()
    results = [
        SiteResults(
            site=s,
            coverage=coverage.get(s),
            report=_value(io, "consistency_report", s),
            evaluation=_value(io, "controller_evaluation", s),
            residuals=_value(io, "model_residuals", s),
            controller_aliases=registry.aliases(client, f"{s}-controller"),
            pimodnn_aliases=registry.aliases(client, f"{s}-pimodnn"),
            last_retrain_utc=_last_materialised(context.instance, "pimodnn_model", s),
        )
        for s in sites
    ]
    table = fleet_table(results)
    out = paths.state_dir() / "fleet"
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "fleet_summary.csv", index=False)
    png = fleet_png(table) if len(table) else None
    if png:
        plots.save_png(png, out / "fleet_summary.png")
    context.log.info(f"fleet of {len(sites)} site(s): {out / 'fleet_summary.csv'}")
    metadata: dict[str, Any] = {
        "sites": len(sites),
        "table": dg.MetadataValue.md(table.to_markdown(index=False, floatfmt=".4g")),
        "csv": dg.MetadataValue.path(str(out / "fleet_summary.csv")),
        "dagster/row_count": len(table),
    }
    if png:
        metadata["plot"] = dg.MetadataValue.md(plots.markdown_image(png, "fleet"))
    return dg.MaterializeResult(metadata=metadata)


fleet_job = dg.define_asset_job(
    "fleet_job",
    # the priors study (and the guideline that reads it) is research, not operations: a site
    # materialises it on demand
    selection=dg.AssetSelection.groups("ingest", "model", "control", "deploy")
    - dg.AssetSelection.assets("prior_value_study", "model_guideline"),
    partitions_def=SITES,
    executor_def=dg.multiprocess_executor.configured(MULTIPROCESS),
    description="One site's chain (a partition; all but the priors study) on the multiprocess "
    "executor: the "
    "instance's run queue runs several sites at once (fleet demo, backfills).",
)

fleet_summary_job = dg.define_asset_job(
    "fleet_summary_job",
    selection=dg.AssetSelection.assets("fleet_summary"),
    executor_def=dg.in_process_executor,
    description="The fleet view, after the sites' runs.",
)

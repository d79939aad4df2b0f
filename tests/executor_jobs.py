"""Small real jobs for the backend and executor tests (Postgres, multiprocess, Celery).
Two partitioned assets over the first two fleet sites: `probe_trends` simulates one day of
the site's EnergyPlus office (pool `warehouse`, tag thermopilot/warehouse=<site>), and
`probe_model` logs an MLflow run (tracking URI from MLFLOW_TRACKING_URI), registers a model
version and sets its `candidate` alias. Jobs are module-level functions so step processes
(multiprocess, Celery workers) can rebuild them with `dg.reconstructable`.
"""

import datetime as dt
import json
import os
from pathlib import Path
from typing import Any

import dagster as dg
from dagster_celery import celery_executor

from pipeline.virtual_site.fleet import fleet_specs

PROBE_DAY = dt.date(2025, 6, 2)
PROBE_SITES = tuple(s.name for s in fleet_specs(2))
probe_sites = dg.StaticPartitionsDefinition(list(PROBE_SITES))
# registered model names carry this tag, so tests sharing one MLflow server do not collide
TAG_ENV = "THERMOPILOT_PROBE_TAG"


def model_name(site: str) -> str:
    return f"{os.environ.get(TAG_ENV, 'probe')}-{site}-probe"


@dg.asset(
    partitions_def=probe_sites,
    pool="warehouse",
    op_tags={"thermopilot/warehouse": "write"},
    group_name="probe",
    kinds={"energyplus"},
)
def probe_trends(context: dg.AssetExecutionContext) -> dict[str, Any]:
    from pipeline import paths
    from pipeline.virtual_site.fleet import simulate_fleet_site

    spec = {s.name: s for s in fleet_specs(2)}[context.partition_key]
    out = paths.state_dir() / "probe" / spec.name
    result = simulate_fleet_site(spec, days=1, out_dir=out, start=PROBE_DAY)
    summary = {
        "site": spec.name,
        "weather": spec.weather,
        "floor_area_m2": spec.building.floor_area_m2,
        "rows": result.rows,
        "coil_energy_kwh": result.report["coil_energy_kwh"],
        "pid": os.getpid(),
    }
    context.add_output_metadata(summary)
    return summary


@dg.asset(partitions_def=probe_sites, group_name="probe", kinds={"mlflow"})
def probe_model(context: dg.AssetExecutionContext, probe_trends: dict[str, Any]) -> dict[str, Any]:
    from mlflow import MlflowClient

    from pipeline.tracking import configure_mlflow

    site = context.partition_key
    mlflow = configure_mlflow(os.environ["MLFLOW_TRACKING_URI"], experiment="fleet-probe")
    with mlflow.start_run(run_name=f"probe-{site}") as run:
        mlflow.set_tags({"site": site, "dagster_run_id": context.run_id})
        mlflow.log_params({"weather": probe_trends["weather"], "site": site})
        mlflow.log_metric("coil_energy_kwh", float(probe_trends["coil_energy_kwh"]))
        mlflow.log_text(json.dumps(probe_trends), "probe/summary.json")
    client = MlflowClient()
    name = model_name(site)
    if not client.search_registered_models(filter_string=f"name = '{name}'"):
        client.create_registered_model(name)
    mv = client.create_model_version(
        name, source=f"{run.info.artifact_uri}/probe", run_id=run.info.run_id
    )
    client.set_registered_model_alias(name, "candidate", mv.version)
    context.add_output_metadata({"mlflow_run_id": run.info.run_id, "version": int(mv.version)})
    return {"site": site, "run_id": run.info.run_id, "model": name, "version": int(mv.version)}


probe_defs = dg.Definitions(
    assets=[probe_trends, probe_model],
    jobs=[
        dg.define_asset_job(
            "probe_multiprocess_job",
            selection=[probe_trends, probe_model],
            partitions_def=probe_sites,
            executor_def=dg.multiprocess_executor,
        ),
        dg.define_asset_job(
            "probe_celery_job",
            selection=[probe_trends, probe_model],
            partitions_def=probe_sites,
            executor_def=celery_executor,
        ),
    ],
)


def probe_multiprocess_job() -> dg.JobDefinition:
    return probe_defs.resolve_job_def("probe_multiprocess_job")


def probe_celery_job() -> dg.JobDefinition:
    return probe_defs.resolve_job_def("probe_celery_job")


def load_run_config(path: Path) -> dict[str, Any]:
    """A run-config file of config/executors/ (YAML)."""
    import yaml

    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert isinstance(data, dict), f"{path}: not a mapping"
    return data

"""The ThermoPilot code location: `dagster dev -w workspace.yaml` loads `defs` from here."""

import dagster as dg

from pipeline.defs import (
    control,
    deploy,
    drift,
    fleet,
    ingest,
    jobs,
    model,
    partitions,
    served,
    sql_assets,
    study,
    virtual_site,
)
from pipeline.defs.resources import resources


@dg.definitions
def defs() -> dg.Definitions:
    return dg.Definitions(
        assets=[
            virtual_site.virtual_site_trends,
            ingest.raw_trends,
            *sql_assets.sql_model_assets(),
            ingest.clean_15min,
            model.regime_windows,
            model.pimodnn_tuning,
            model.pimodnn_model,
            model.consistency_report,
            model.model_guideline,
            study.prior_value_study,
            control.pimodnn_ensemble,
            control.sac_agent,
            control.controller_evaluation,
            deploy.deployable_controller,
            drift.model_residuals,
            fleet.fleet_summary,
        ],
        asset_checks=[*ingest.CLEAN_CHECKS, *model.MODEL_CHECKS, *control.CONTROL_CHECKS],
        jobs=[
            jobs.demo_job,
            drift.retrain_job,
            drift.model_retrain_job,
            drift.ingest_job,
            fleet.fleet_job,
            fleet.fleet_summary_job,
        ],
        sensors=[
            drift.residual_drift_sensor,
            drift.landing_sensor,
            partitions.site_files_sensor,
            served.served_site_sensor,
        ],
        schedules=[drift.weekly_retrain],
        resources=resources(),
    )

"""The ThermoPilot code location: `dagster dev -w workspace.yaml` loads `defs` from here."""

import dagster as dg

from pipeline.defs import control, ingest, jobs, model, sql_assets, study, virtual_site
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
            model.pimodnn_model,
            model.consistency_report,
            model.model_guideline,
            study.prior_value_study,
            control.pimodnn_ensemble,
            control.sac_agent,
            control.controller_evaluation,
        ],
        asset_checks=[*ingest.CLEAN_CHECKS, *model.MODEL_CHECKS, *control.CONTROL_CHECKS],
        jobs=[jobs.demo_job],
        resources=resources(),
    )

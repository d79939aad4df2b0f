"""The demo chain for real on a short span: EnergyPlus virtual site -> DuckDB ingest ->
clean_15min -> regime_windows -> pimodnn_model (MLflow run + registered version) ->
consistency_report with its blocking checks."""

from __future__ import annotations

import json
from pathlib import Path

import dagster as dg
import numpy as np
import pytest

from pipeline.definitions import defs as load_defs
from pipeline.defs import model as model_defs
from pipeline.defs.resources import resources
from pipeline.paths import PROJECT_ROOT


@pytest.mark.slow
def test_demo_chain_materialises_and_registers_a_model(isolated_state: Path) -> None:
    import mlflow

    defs = load_defs()
    job = defs.resolve_job_def("demo_job")
    run_config = {
        "ops": {
            "virtual_site_trends": {"config": {"days": 12, "start": "2025-06-24"}},
            "regime_windows": {"config": {"train_days": 3, "val_days": 1, "test_days": 1}},
            "pimodnn_model": {"config": {"epochs": 3}},
            "prior_value_study": {
                "config": {
                    "train_days": [2, 3],
                    "val_days": 1,
                    "test_days": 1,
                    "seeds": 1,
                    "variants": ["lstm", "modnn_c", "pimodnn"],
                    "epochs": 2,
                    "workers": 1,
                }
            },
        }
    }
    instance = dg.DagsterInstance.ephemeral()
    result = job.execute_in_process(run_config=run_config, instance=instance, raise_on_error=False)
    mats = {
        m.asset_key.to_user_string(): m.materialization.metadata
        for m in result.get_asset_materialization_events()
    }
    expected = {"virtual_site_trends", "raw_trends", "clean_15min", "regime_windows"}
    expected |= {"pimodnn_model", "consistency_report", "prior_value_study"}
    assert expected <= set(mats)
    study = mats["prior_value_study"]
    assert study["runs"].value == 6 and study["constrained_runs_max_trv_ch"].value == 0.0
    assert "RI on" not in study["rule_importance"].value  # a table, the plots are in the report
    assert "data:image/png;base64," in study["report"].value
    # the regime change of sites/virtual_office.toml (2025-07-01) is inside the span:
    # the windows come from the current regime only
    assert mats["regime_windows"]["regime"].value == "heat_lamps"
    raw = mats["raw_trends"]
    assert raw["rows_in"].value == raw["rows_kept"].value + raw["rows_quarantined"].value
    report = mats["consistency_report"]
    assert report["constrained"].value is True
    assert report["trv_ch"].value == 0.0 and report["wrong_sign_fraction"].value == 0.0
    assert "data:image/png;base64," in report["report"].value
    checks = {c.check_name: c.passed for c in result.get_asset_check_evaluations()}
    assert checks["trv_is_zero"] and checks["dtdu_sign_is_right"]
    # three epochs are not enough to be accurate: the blocking gate says so honestly
    gate = report["mae_c"].value <= report["mae_threshold_c"].value
    assert checks["mae_under_threshold"] == gate and result.success == gate
    # MLflow: the run has per-epoch losses and the consistency numbers; a version is registered
    registered = json.loads(
        (isolated_state / "assets" / "pimodnn_model" / "__all__.json").read_text()
    )["value"]
    mlflow.set_tracking_uri(f"sqlite:///{isolated_state / 'mlflow' / 'mlflow.db'}")
    client = mlflow.MlflowClient()
    run = client.get_run(registered["run_id"])
    assert len(client.get_metric_history(run.info.run_id, "val_loss")) == 3
    assert run.data.metrics["trv_ch"] == 0.0
    version = client.get_model_version("virtual-office-pimodnn", registered["version"])
    assert version.tags["variant"] == "pimodnn"
    loaded = mlflow.pyfunc.load_model(f"models:/virtual-office-pimodnn/{registered['version']}")
    windows = np.zeros((2, 192, 7), np.float32)
    windows[..., 0], windows[..., 2], windows[..., 6] = 23.0, 25.0, 1.0
    more_cooling = windows.copy()
    more_cooling[:, 96:, 1] = -3000.0  # 3 kW of cooling over the horizon
    base, cooled = loaded.predict(windows), loaded.predict(more_cooling)
    assert base.shape == (2, 96) and np.isfinite(base).all()
    assert (cooled <= base).all() and (cooled < base).any()
    if gate:  # the guideline reads the report and the study it depends on
        assert mats["model_guideline"]["1. accurate enough"].value == "pass"

    # consistency_report alone, as from the UI: it loads the spans, clean table and model that
    # its upstream materialised (through the IO manager), not whatever a file holds now
    again = dg.materialize(
        [*defs.assets, *model_defs.MODEL_CHECKS],  # type: ignore[misc]
        instance=instance,
        resources=resources(),
        selection=[model_defs.consistency_report],
        raise_on_error=False,
    )
    md = {
        m.asset_key.to_user_string(): m.materialization.metadata
        for m in again.get_asset_materialization_events()
    }["consistency_report"]
    spans = json.loads((isolated_state / "assets" / "regime_windows" / "__all__.json").read_text())
    assert md["n_test_windows"].value == spans["value"]["windows"]["test"]
    assert md["mae_c"].value == report["mae_c"].value  # same model, same spans, same data
    stored = json.loads(
        (isolated_state / "assets" / "consistency_report" / "__all__.json").read_text()
    )
    assert stored["value"]["model_version"] == registered["version"]


def test_site_file_of_the_demo_is_the_virtual_one() -> None:
    from pipeline.defs.site_resource import DEFAULT_SITE_FILE

    assert DEFAULT_SITE_FILE == PROJECT_ROOT / "sites" / "virtual_office.toml"

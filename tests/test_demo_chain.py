"""The demo chain for real on a short span: EnergyPlus virtual site -> DuckDB ingest ->
clean_15min -> regime_windows -> pimodnn_model (MLflow run + registered version) ->
consistency_report with its blocking checks -> ensemble -> a short SAC run -> closed loop on
EnergyPlus -> the controller bundle and the registry."""

from __future__ import annotations

import json
from pathlib import Path

import dagster as dg
import numpy as np
import pytest

from pipeline.cli.fleet import PROFILES
from pipeline.definitions import defs as load_defs
from pipeline.defs import model as model_defs
from pipeline.defs.resources import resources
from pipeline.paths import PROJECT_ROOT
from tests.dagster_sites import instance_with_sites

SITE = "virtual-office"  # the partition of sites/virtual_office.toml

# control and deploy at test size (the fleet demo's smoke profile): a few hundred transitions,
# one day of closed loop
SMALL_CONTROL = {
    k: PROFILES["smoke"][k]
    for k in ("pimodnn_ensemble", "sac_agent", "controller_evaluation", "deployable_controller")
}


@pytest.mark.slow
def test_demo_chain_materialises_and_registers_a_model(isolated_state: Path) -> None:
    import mlflow

    defs = load_defs()
    job = defs.resolve_job_def("demo_job")
    run_config = {
        "ops": {
            "virtual_site_trends": {"config": {"days": 12, "start": "2025-06-24"}},
            "regime_windows": {"config": {"train_days": 3, "val_days": 1, "test_days": 1}},
            # two trials of three epochs: the study runs for real, its best feeds the model
            "pimodnn_tuning": {"config": {"trials": 2, "epochs": 3}},
            "pimodnn_model": {"config": {"epochs": 3}},
            **SMALL_CONTROL,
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
    instance = instance_with_sites(SITE)
    result = job.execute_in_process(
        run_config=run_config, instance=instance, partition_key=SITE, raise_on_error=False
    )
    mats = {
        m.asset_key.to_user_string(): m.materialization.metadata
        for m in result.get_asset_materialization_events()
    }
    expected = {"virtual_site_trends", "raw_trends", "clean_15min", "regime_windows"}
    expected |= {"pimodnn_tuning", "pimodnn_model", "consistency_report", "prior_value_study"}
    assert expected <= set(mats)
    tuned = mats["pimodnn_tuning"]  # a real two-trial study whose best settings the model took
    assert tuned["tuned"].value is True and tuned["n_complete"].value + tuned["n_pruned"].value == 2
    assert tuned["max_trv_ch"].value == 0.0 and "data:image/png;base64," in tuned["plots"].value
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
        (isolated_state / "assets" / "pimodnn_model" / f"{SITE}.json").read_text()
    )["value"]
    mlflow.set_tracking_uri(f"sqlite:///{isolated_state / 'mlflow' / 'mlflow.db'}")
    client = mlflow.MlflowClient()
    run = client.get_run(registered["run_id"])
    assert len(client.get_metric_history(run.info.run_id, "val_loss")) == 3
    assert run.data.metrics["trv_ch"] == 0.0
    best = tuned["best_params"].value
    assert registered["tuning"]["params"] == best and registered["tuning"]["study"]
    for k, v in best.items():  # the fitted settings are the study's best
        assert run.data.params[k] == str(v), k
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id, "tuning")}
    assert "tuning/optimization_history.png" in artifacts and "tuning/study.json" in artifacts
    assert (
        "chosen on validation by study"
        in (isolated_state / "models" / SITE / "report" / "report.md").read_text()
    )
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
        partition_key=SITE,
        raise_on_error=False,
    )
    md = {
        m.asset_key.to_user_string(): m.materialization.metadata
        for m in again.get_asset_materialization_events()
    }["consistency_report"]
    spans = json.loads((isolated_state / "assets" / "regime_windows" / f"{SITE}.json").read_text())
    assert md["n_test_windows"].value == spans["value"]["windows"]["test"]
    assert md["mae_c"].value == report["mae_c"].value  # same model, same spans, same data
    stored = json.loads(
        (isolated_state / "assets" / "consistency_report" / f"{SITE}.json").read_text()
    )
    assert stored["value"]["model_version"] == registered["version"]


def _lenient_site(tmp: Path) -> Path:
    """The virtual site with gates a test-sized model and agent can pass, so every asset runs."""
    text = (PROJECT_ROOT / "sites" / "virtual_office.toml").read_text()
    text = text.replace("[control]\n", "[control]\nmax_violation_ch_per_day = 1000.0\n", 1)
    text += "\n[model]\nmae_threshold_c = 5.0\n"
    path = tmp / "virtual_office_lenient.toml"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_a_short_sac_run_end_to_end_through_the_assets(
    tmp_path: Path, isolated_state: Path
) -> None:
    from pipeline.defs.io_manager import JsonIOManager
    from pipeline.defs.site_resource import SiteResource

    defs = load_defs()
    res = {**resources(), "site": SiteResource(site_file=str(_lenient_site(tmp_path)))}
    run_config = {
        "ops": {
            "virtual_site_trends": {"config": {"days": 16, "start": "2025-06-24"}},
            "regime_windows": {"config": {"train_days": 5, "val_days": 2, "test_days": 2}},
            "pimodnn_tuning": {"config": {"trials": 2, "epochs": 3}},
            "pimodnn_model": {"config": {"epochs": 3}},
            **SMALL_CONTROL,
        }
    }
    selection = dg.AssetSelection.groups(
        "ingest", "model", "control", "deploy"
    ) - dg.AssetSelection.assets("prior_value_study", "model_guideline", "model_residuals")
    with dg.instance_for_test() as instance:
        instance = instance_with_sites(SITE, instance=instance)

        def run(config: dict) -> dict[str, bool]:
            result = dg.materialize(
                [*defs.assets, *defs.asset_checks],  # type: ignore[misc]
                instance=instance,
                resources=res,
                run_config=config,
                selection=selection,
                partition_key=SITE,
            )
            assert result.success
            return {
                m.asset_key.to_user_string(): m.materialization.metadata["cached"].value
                for m in result.get_asset_materialization_events()
                if "cached" in m.materialization.metadata
            }

        cached = (
            "pimodnn_tuning",
            "pimodnn_model",
            "sac_agent",
            "controller_evaluation",
            "deployable_controller",
        )
        first = run(run_config)
        assert {k: first[k] for k in cached} == dict.fromkeys(cached, False)
        # the same inputs again: the fit, the agent, the evaluation and the bundle are re-used
        assert {k: run(run_config)[k] for k in cached} == dict.fromkeys(cached, True)
        # a changed input misses from there on down, and only there
        seed = {"config": {**run_config["ops"]["sac_agent"]["config"], "seed": 7}}
        changed = run({"ops": {**run_config["ops"], "sac_agent": seed}})
        assert {k: changed[k] for k in cached} == {
            "pimodnn_tuning": True,  # the study is re-used: the rows it reads did not change
            "pimodnn_model": True,
            "sac_agent": False,
            "controller_evaluation": False,
            "deployable_controller": False,
        }
    io = JsonIOManager()
    agent = io.value(dg.AssetKey("sac_agent"), SITE)
    assert Path(agent.path).is_file() and agent.curve and agent.term_scales["baseline"]["bonus"] > 0
    ev = io.value(dg.AssetKey("controller_evaluation"), SITE)
    contract = {
        "days",
        "dates",
        "saving_fraction",
        "agent_violation_ch_per_day",
        "baseline_violation_ch_per_day",
        "agent_coil_kwh",
        "baseline_coil_kwh",
        "agent_peak_kw",
        "baseline_peak_kw",
        "saving_fraction_vs_economizer",
        "agent_fan_kwh",
        "baseline_fan_kwh",
        "agent_electric_kwh",
        "baseline_electric_kwh",
        "model_gap",
        "generalisation",
        "per_day",
    }
    assert contract <= set(ev) and ev["days"] == 1 and len(ev["per_day"]) == 1
    spans = io.value(dg.AssetKey("regime_windows"), SITE).spans
    assert ev["dates"][0] >= str(spans.val.stop_ts.tz_convert("America/New_York").date())
    # the teacher passed the site trial on the validation days, never the test days
    trial = agent.teacher["trial"]
    val_start = str(spans.val.start_ts.tz_convert("America/New_York").date())
    assert trial["tried"] >= 1 and trial["days"] and trial["violation_ch_per_day"] is not None
    assert val_start <= trial["days"][0] and trial["days"][-1] < ev["dates"][0]
    dep = io.value(dg.AssetKey("deployable_controller"), SITE)
    assert (Path(dep["bundle"]) / "policy.onnx").is_file() and dep["aliases"]["candidate"] == dep[
        "version"
    ]
    assert dep["pimodnn_aliases"]["production"] is not None  # its consistency checks passed
    assert {"comfort_guard_k", "agent_guard_share"} <= set(ev)
    # one verdict: the asset's and the MLflow version's description are the same table
    import mlflow

    from pipeline.tracking import configure_mlflow

    configure_mlflow()
    client = mlflow.MlflowClient()
    head = "**production**" if dep["production"] else "**candidate**"
    assert dep["verdict"].startswith(head) and "| electric saving vs G36" in dep["verdict"]
    assert client.get_model_version(dep["model_name"], dep["version"]).description == dep["verdict"]
    assert client.get_registered_model(dep["model_name"]).description
    # the ensemble's members are runs, nested under the ensemble's run
    runs = mlflow.search_runs(experiment_names=["thermopilot"], output_format="list")
    parents = [r for r in runs if r.info.run_name == f"pimodnn_ensemble-{SITE}"]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents[0].info.run_id]
    members = SMALL_CONTROL["pimodnn_ensemble"]["config"]["members"]
    assert len(parents) == 1 and len(children) == members - 1


def test_site_file_of_the_demo_is_the_virtual_one() -> None:
    from pipeline.defs.site_resource import DEFAULT_SITE_FILE

    assert DEFAULT_SITE_FILE == PROJECT_ROOT / "sites" / "virtual_office.toml"

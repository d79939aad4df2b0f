"""Deploy group: deployable_controller — the bundle, its checks, and the registry gate."""

import datetime as dt
import json
import shutil
from pathlib import Path
from typing import Any

import dagster as dg

from pipeline import paths
from pipeline.control.refs import AgentRef, EnsembleRef, config_key
from pipeline.defs.partitions import SITES
from pipeline.defs.resources import MlflowResource
from pipeline.defs.site_resource import SiteResource
from pipeline.modnn.model_ref import ModelRef
from pipeline.modnn.windows import RegimeWindows


def deploy_dir(site: str) -> Path:
    p = paths.state_dir() / "deploy" / site
    p.mkdir(parents=True, exist_ok=True)
    return p


def _good_observation(
    clean_last: dict[str, float], units: dict[str, str], ts: dt.datetime
) -> dict[str, Any]:
    """A plausible observation in the site's units (the last clean row) for the shield check."""
    from pipeline.deploy.runtime import from_si

    si = {
        "zone_temp": clean_last["zone_temp_c"],
        "outdoor_temp": clean_last["outdoor_temp_c"],
        "solar": max(clean_last["solar_w_m2"], 0.0),
        "occupancy": clean_last["occupancy"],
    }
    return {r: from_si(v, units[r]) for r, v in si.items()} | {"timestamp": ts.isoformat()}


class DeployConfig(dg.Config):
    min_saving: float | None = None  # default: the site file's [deploy] min_saving


CLOSED_LOOP_CARD = (
    "saving_fraction",
    "agent_electric_kwh",
    "baseline_electric_kwh",
    "cost_saving_fraction",
    "coil_saving_fraction",
    "prior_rules_saving_fraction",
    "agent_violation_ch_per_day",
    "baseline_violation_ch_per_day",
)


def _card(
    rw: RegimeWindows,
    model: ModelRef,
    ens: EnsembleRef,
    agent: AgentRef,
    report: dict[str, Any],
    evaluation: dict[str, Any],
    run_id: str,
) -> dict[str, Any]:
    """The model card: what the controller was made from and how it did."""
    return {
        "regime": rw.regime,
        "data_span_utc": [str(rw.spans.train.start_ts), str(rw.spans.test.stop_ts)],
        "pimodnn_version": model.version,
        "ensemble_seeds": ens.seeds,
        "agent_key": agent.key,
        "agent_config": agent.config,
        "reward_weights": agent.reward_weights,
        "consistency": {k: report[k] for k in ("mae_c", "trv_ch", "wrong_sign_fraction")},
        "closed_loop": {k: evaluation[k] for k in CLOSED_LOOP_CARD},
        "dagster_run_id": run_id,
    }


def _model_gates(
    cfg: Any, report: dict[str, Any], evaluation: dict[str, Any], min_saving: float
) -> list[Any]:
    """The gates decided before the bundle exists (so the model card can carry them)."""
    from pipeline.deploy.gate import closed_loop_gate, consistency_gate

    limit = evaluation["comfort_limit_ch_per_day"]
    return [
        consistency_gate(report, cfg.model.mae_threshold_c),
        closed_loop_gate(evaluation, limit, min_saving),
    ]


def _bundle_gate(folder: Path, cfg: Any, onnx_diff: float) -> Any:
    from pipeline.deploy.build import check_bundle
    from pipeline.deploy.bundle import bundle_spec

    now = dt.datetime(2025, 8, 1, 14, 0, tzinfo=dt.UTC)  # an occupied hour, for the shield test
    si = {"zone_temp_c": 23.0, "outdoor_temp_c": 28.0, "solar_w_m2": 300.0, "occupancy": 3.0}
    good = _good_observation(si, bundle_spec(cfg)["units"], now)
    return check_bundle(folder, onnx_diff, good, now)


def _install_current(folder: Path, site: str) -> Path:
    current = deploy_dir(site) / "current"
    shutil.rmtree(current, ignore_errors=True)
    shutil.copytree(folder, current)
    return current


def _register(
    mlflow: Any,
    current: Path,
    site: str,
    gates: list[Any],
    tags: dict[str, str],
    evaluation: dict[str, Any],
) -> dict[str, Any]:
    from pipeline.deploy import registry
    from pipeline.deploy.gate import decide
    from pipeline.deploy.verdict import verdict_table

    client = mlflow.client()
    model_name = f"{site}-controller"
    with client.start_run(run_name=f"deployable_controller-{site}"):
        version = registry.register_controller(client, current, model_name, tags, site)
    verdict = verdict_table(gates, decide(gates), evaluation)
    decision = registry.gate_version(client, model_name, version, gates, description=verdict)
    return {
        "verdict": verdict,
        "bundle": str(current),
        "model_name": model_name,
        "version": version,
        "aliases": registry.aliases(client, model_name),
        "pimodnn_aliases": registry.aliases(client, f"{site}-pimodnn"),
        "gates": [g.to_dict() for g in gates],
        "production": decision.production,
        "decision": decision.summary,
    }


@dg.asset(
    group_name="deploy",
    partitions_def=SITES,
    kinds={"onnx", "mlflow"},
    description="The controller bundle a site controller runs without the training stack "
    "(ONNX policy + shield + model card + checksums) at `state/deploy/SITE/current/`, registered "
    "as `SITE-controller`: `candidate` always, `production` only when every gate passed.",
)
def deployable_controller(
    context: dg.AssetExecutionContext,
    config: DeployConfig,
    site: SiteResource,
    mlflow: MlflowResource,
    regime_windows: RegimeWindows,
    pimodnn_model: ModelRef,
    pimodnn_ensemble: EnsembleRef,
    consistency_report: dict[str, Any],
    sac_agent: AgentRef,
    controller_evaluation: dict[str, Any],
) -> dg.Output[dict[str, Any]]:
    from stable_baselines3 import SAC

    from pipeline.deploy.bundle import make_bundle

    cfg = site.load(context.partition_key)
    name = regime_windows.site
    min_saving = config.min_saving if config.min_saving is not None else cfg.deploy.min_saving
    key = config_key(sac_agent.key, controller_evaluation, consistency_report["mae_c"], min_saving)
    folder = deploy_dir(name) / key
    done = deploy_dir(name) / f"{key}.registered.json"  # beside the bundle: its files are summed
    if done.exists() and folder.exists():
        out: dict[str, Any] = json.loads(done.read_text())
        current = _install_current(folder, name)
        context.log.info(f"deployable_controller: cached bundle {key} (version {out['version']})")
        md = {
            "cached": True,
            "version": out["version"],
            **({"verdict": dg.MetadataValue.md(out["verdict"])} if "verdict" in out else {}),
            "bundle": dg.MetadataValue.path(str(current)),
        }
        return dg.Output(out, metadata=md)
    card = _card(
        regime_windows,
        pimodnn_model,
        pimodnn_ensemble,
        sac_agent,
        consistency_report,
        controller_evaluation,
        context.run_id,
    )
    from pipeline.deploy.verdict import verdict_rows

    gates = _model_gates(cfg, consistency_report, controller_evaluation, min_saving)
    card["gates"] = {
        figure: f"{value} (bar {bar}: {result})" if bar != "—" else value
        for figure, value, bar, result in verdict_rows(gates, controller_evaluation)
    }
    made = make_bundle(
        SAC.load(sac_agent.path, device="cpu"),
        cfg,
        card,
        folder,
        float(sac_agent.config.get("residual_scale", 0.0)),
        (sac_agent.teacher or {}).get("settings"),
    )
    gates.append(_bundle_gate(folder, cfg, made["onnx_max_abs_diff"]))
    current = _install_current(folder, name)
    tags = {
        "dagster_run_id": context.run_id,
        "pimodnn_versions": pimodnn_model.version,
        "ensemble_seeds": str(pimodnn_ensemble.seeds),
        "data_span_utc": str(card["data_span_utc"]),
        "agent_key": sac_agent.key,
    }
    out = _register(mlflow, current, name, gates, tags, controller_evaluation)
    done.write_text(json.dumps(out, indent=1, default=str))
    context.log.info(
        f"{out['model_name']} v{out['version']}: {out['decision']}; aliases {out['aliases']}"
    )
    return dg.Output(
        out,
        metadata={
            "bundle": dg.MetadataValue.path(str(current)),
            "version": out["version"],
            "production": out["production"],
            "decision": out["decision"],
            "verdict": dg.MetadataValue.md(out["verdict"]),
            "aliases": dg.MetadataValue.json(out["aliases"]),
            "gates": dg.MetadataValue.json(out["gates"]),
            "onnx_max_abs_diff": float(f"{made['onnx_max_abs_diff']:.2g}"),
            "cached": False,
        },
    )

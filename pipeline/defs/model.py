"""Model group: regime_windows -> pimodnn_model (MLflow run + registered version) ->
consistency_report, and model_guideline (the paper's four-step verdict, which also reads the
prior-value study).

Every edge an asset reads is an input: the IO manager (defs/io_manager.py) hands over the clean
table reference, the spans, the model reference and the report, so a re-run of one asset sees
exactly what its upstream materialised. Checks take the report's value.
"""

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import dagster as dg
import pandas as pd

from pipeline import paths, plots
from pipeline.control.refs import config_key
from pipeline.defs.handoff import clean_frame
from pipeline.defs.partitions import HEAVY_OP, SITES, WAREHOUSE_OP
from pipeline.defs.resources import MlflowResource, WarehouseResource
from pipeline.defs.site_resource import SiteResource
from pipeline.modnn.model_ref import ModelRef
from pipeline.modnn.tuning_ref import TuningRef
from pipeline.modnn.windows import RegimeWindows
from pipeline.trends.clean_table import CleanTable

REPORT_METRICS = (
    "mae_c",
    "rmse_c",
    "trv_ch",
    "trv_plus_ch",
    "trv_minus_ch",
    "wrong_sign_fraction",
)


def _model_dir(site_name: str) -> Path:
    p = paths.state_dir() / "models" / site_name
    p.mkdir(parents=True, exist_ok=True)
    return p


class RegimeWindowsConfig(dg.Config):
    """Chronological days of the current regime for training, validation and test."""

    train_days: float = 30
    val_days: float = 7
    test_days: float = 15
    regime: str | None = None  # default: the regime in force at the end of the data
    # a local date: record a regime boundary there (the drift sensor's retrain runs set it,
    # with `regime` as its name) before splitting, so the model learns the new regime only
    record_boundary: str | None = None


def _relabel(
    clean: pd.DataFrame, config: RegimeWindowsConfig, site: Any, duckdb: Any
) -> pd.DataFrame:
    """Regime labels from the declared and the recorded boundaries, the drift sensor's too
    (a boundary recorded after clean_15min was built counts)."""
    from pipeline.trends import regimes

    with duckdb.get_connection(site.site.name) as con:
        recorded = regimes.recorded_regimes(con, site)
        if config.record_boundary:
            start = pd.Timestamp(config.record_boundary).tz_localize(site.tz).tz_convert("UTC")
            name = config.regime or f"drift_{config.record_boundary}"
            if (name, start) not in recorded:
                regimes.record_regime(con, site, name, start, "drift_sensor")
                recorded = regimes.recorded_regimes(con, site)
    out = clean.copy()
    labels = regimes.regime_labels(out["ts_utc"], regimes.all_boundaries(site, recorded))
    out["regime"] = labels.to_numpy()
    return out


def _spans_table(rw: RegimeWindows) -> str:
    rows = [
        {
            "span": s.name,
            "start_utc": str(s.start_ts),
            "stop_utc": str(s.stop_ts),
            "days": round(s.days, 2),
            "windows": rw.windows[s.name],
        }
        for s in rw.spans.all()
    ]
    return pd.DataFrame(rows).to_markdown(index=False)


@dg.asset(
    group_name="model",
    partitions_def=SITES,
    op_tags=WAREHOUSE_OP,
    kinds={"python"},
    description="Train/validation/test spans of the current regime (declared in the site file or "
    "recorded by the drift sensor), chronological, never crossing a regime boundary or a long gap.",
)
def regime_windows(
    context: dg.AssetExecutionContext,
    config: RegimeWindowsConfig,
    site: SiteResource,
    duckdb: WarehouseResource,
    clean_15min: CleanTable,
) -> dg.Output[RegimeWindows]:
    from pipeline.modnn.timeline import timeline_png
    from pipeline.modnn.windows import split_spans, window_starts

    clean = _relabel(clean_frame(clean_15min), config, site.load(context.partition_key), duckdb)
    regime = config.regime or str(clean["regime"].iloc[-1])
    try:
        spans = split_spans(
            clean, config.train_days, config.val_days, config.test_days, regime=regime
        )
    except ValueError as e:
        raise dg.Failure(f"regime {regime!r}: {e}") from e
    rw = RegimeWindows(
        site=clean_15min.site,
        regime=regime,
        spans=spans,
        windows={s.name: int(len(window_starts(clean, s))) for s in spans.all()},
        days={"train": config.train_days, "val": config.val_days, "test": config.test_days},
        clean_sha256=clean_15min.sha256,
    )
    context.log.info(f"regime {regime!r}: windows {rw.windows}")
    regimes_in_data = sorted(clean["regime"].astype(str).unique().tolist())
    timeline = plots.markdown_image(timeline_png(clean, spans), "timeline")
    return dg.Output(
        rw,
        metadata={
            "regime": regime,
            "regimes_in_data": dg.MetadataValue.json(regimes_in_data),
            "spans": dg.MetadataValue.md(_spans_table(rw)),
            "timeline": dg.MetadataValue.md(timeline),
        },
    )


def _same_clean(clean_15min: CleanTable, **handoffs: Any) -> None:
    """Every hand-off was made from this clean table (a stale one is a Failure naming it)."""
    for name, value in handoffs.items():
        if value.clean_sha256 != clean_15min.sha256:
            raise dg.Failure(f"{name} was made from another clean_15min: materialise it again")


class ModelTuningConfig(dg.Config):
    """The study's budget; None: the site file's `[model.tune]` (its defaults: 24 trials,
    900 s, one worker)."""

    trials: int | None = None
    timeout_s: float | None = None
    workers: int | None = None
    finalists: int | None = None
    variant: str = "pimodnn"
    # None: the site file's [model.fit], else the model's defaults (200 epochs, patience 10)
    epochs: int | None = None
    patience: int | None = None


@dg.asset(
    group_name="model",
    partitions_def=SITES,
    op_tags=HEAVY_OP,
    kinds={"optuna"},
    description="The zone model's settings chosen on the validation span by an Optuna study "
    "(TPE, median pruning; the test span is never read). Re-used while the rows it reads are "
    "unchanged, so weekly retrains re-tune only when the regime changes. [model.fit] wins.",
)
def pimodnn_tuning(
    context: dg.AssetExecutionContext,
    config: ModelTuningConfig,
    site: SiteResource,
    clean_15min: CleanTable,
    regime_windows: RegimeWindows,
) -> dg.Output[TuningRef]:
    from pipeline.modnn.config import site_fit_changes
    from pipeline.study import tuning

    _same_clean(clean_15min, regime_windows=regime_windows)
    cfg = site.load(context.partition_key)
    plan = cfg.model.tune
    trials = plan.trials if config.trials is None else config.trials
    base = _model_config(
        ModelTrainingConfig(variant=config.variant, epochs=config.epochs, patience=config.patience),
        cfg.model.fit,
    )
    empty = TuningRef(regime_windows.site, config.variant, clean_15min.sha256)
    if trials == 0:
        context.log.info("[model.tune] trials = 0: the defaults and [model.fit], not tuned")
        md: dict[str, Any] = {"tuned": False, "cached": False, "why": "[model.tune] trials = 0"}
        return dg.Output(empty, metadata=md)
    fixed = sorted(site_fit_changes(cfg.model.fit))
    try:
        budget = tuning.Budget(
            trials,
            plan.timeout_s if config.timeout_s is None else config.timeout_s,
            plan.workers if config.workers is None else config.workers,
            plan.finalists if config.finalists is None else config.finalists,
        )
    except ValueError as e:
        raise dg.Failure(f"pimodnn_tuning: {e}") from e
    folder = tuning.tuning_dir(regime_windows.site)

    def line(study: Any, trial: Any) -> None:
        context.log.info(tuning.trial_line(study, trial, budget.trials))

    try:
        out = tuning.tune(
            regime_windows.site,
            clean_frame(clean_15min),
            regime_windows.spans,
            base,
            fixed,
            cfg.model.load_levels_kw,
            budget,
            folder=folder,
            storage=_tuning_storage(context),
            seed=plan.seed,
            on_trial=line,
            say=context.log.info,
        )
    except ValueError as e:  # nothing to tune, or no trial completed
        raise dg.Failure(f"pimodnn_tuning: {e}") from e
    ref = TuningRef(
        site=regime_windows.site,
        variant=config.variant,
        clean_sha256=clean_15min.sha256,
        params=out["best_params"],
        study=out["study"],
        key=out["key"],
        storage=out["storage"],
        best_value_c=out["best_value_c"],
        n_trials=out["n_trials"],
        seconds=out["seconds"],
        result_json=str(folder / f"{out['key']}.json"),
        plots_dir=str(folder / out["key"]),
    )
    reused = out["reused_trials"] >= budget.trials
    images = "\n\n".join(
        plots.markdown_image(Path(p).read_bytes(), name) for name, p in out["plots"].items()
    )
    return dg.Output(
        ref,
        metadata={
            "tuned": True,
            "cached": reused,  # every trial of the budget was in the stored study already
            "study": out["study"],
            "storage": out["storage"],
            "best_value_c": round(float(out["best_value_c"]), 4),
            "selection": out["selection"],
            "finalists": dg.MetadataValue.md(_finalists_table(out)),
            "best_params": dg.MetadataValue.json(out["best_params"]),
            "trials": dg.MetadataValue.md(_trials_table(out)),
            "n_complete": out["n_complete"],
            "n_pruned": out["n_pruned"],
            "n_failed": out["n_failed"],
            "max_trv_ch": float(out["max_trv_ch"]),
            "max_wrong_sign_fraction": float(out["max_wrong_sign_fraction"]),
            "importances": dg.MetadataValue.json(out["importances"]),
            "seconds": out["seconds"],
            "plots": dg.MetadataValue.md(images),
        },
    )


def _trials_table(out: dict[str, Any]) -> str:
    rows = [
        {
            "trial": t["number"] + 1,
            "state": t["state"],
            "val MAE °C": t["value_c"],
            "TRV °C·h": t.get("trv_ch"),
            "epochs": t.get("epochs", t.get("pruned_at_epoch")),
            **t["params"],
        }
        for t in out["trials"]
    ]
    return pd.DataFrame(rows).to_markdown(index=False, floatfmt=".4g")


def _finalists_table(out: dict[str, Any]) -> str:
    if not out["finalists"]:
        return "no finalists: the best trial alone"
    rows = [
        {"trial": r["trial"] + 1, "mean val MAE °C": r["mean_c"], **r["value_by_seed_c"]}
        for r in out["finalists"]
    ]
    return pd.DataFrame(rows).to_markdown(index=False, floatfmt=".4g")


def _tuning_storage(context: dg.AssetExecutionContext) -> str | None:
    """The fleet's Postgres when the Dagster instance runs on it (several processes or machines
    then tune one study); None: the site's SQLite file under state/tuning."""
    from pipeline.services.postgres import optuna_database_url

    storage = type(context.instance.run_storage).__name__
    return optuna_database_url() if "Postgres" in storage else None


class ModelTrainingConfig(dg.Config):
    variant: str = "pimodnn"
    seed: int = 0
    # None: the site file's [model.fit], else the model's defaults (200 epochs, patience 10)
    epochs: int | None = None
    patience: int | None = None
    threads: int = 1  # one thread beats two for a model this small (benchmarks/)


@dg.asset(
    group_name="model",
    partitions_def=SITES,
    op_tags=HEAVY_OP,
    kinds={"pytorch", "mlflow"},
    description="A PI-ModNN (or an ablation variant) trained on the regime's training span with "
    "early stopping on its validation span; logged to MLflow and registered as `SITE-pimodnn`.",
)
def pimodnn_model(
    context: dg.AssetExecutionContext,
    config: ModelTrainingConfig,
    mlflow: MlflowResource,
    site: SiteResource,
    clean_15min: CleanTable,
    regime_windows: RegimeWindows,
    pimodnn_tuning: TuningRef,
) -> dg.Output[ModelRef]:
    from pipeline.modnn.train import fit, format_progress

    _same_clean(clean_15min, regime_windows=regime_windows, pimodnn_tuning=pimodnn_tuning)
    clean = clean_frame(clean_15min)
    tuned = pimodnn_tuning.tuned and pimodnn_tuning.variant == config.variant
    if pimodnn_tuning.tuned and not tuned:
        context.log.info(
            f"pimodnn_tuning tuned {pimodnn_tuning.variant}, not {config.variant}: its defaults"
        )
    model_cfg = _model_config(
        config,
        site.load(context.partition_key).model.fit,
        pimodnn_tuning.params if tuned else {},
    )
    site_name = regime_windows.site
    key = config_key(model_cfg.to_dict(), regime_windows.spans.to_dict(), clean_15min.sha256)
    cache = _model_dir(site_name) / "fits" / key
    if (cache / "ref.json").exists():  # the same data and configuration: the same model
        ref = ModelRef.from_dict(json.loads((cache / "ref.json").read_text()))
        context.log.info(f"pimodnn_model: cached fit {key} (version {ref.version}), not refitted")
        _copy_current(cache, site_name)
        md: dict[str, Any] = {"cached": True, "model_version": ref.version, "cache_key": key}
        return dg.Output(ref, metadata=md)

    def progress(stats: Any, eta: float) -> None:
        context.log.info(format_progress(stats, eta, model_cfg.epochs))

    result = fit(clean, regime_windows.spans, model_cfg, progress=progress)
    ref = _log_fit(
        mlflow,
        result,
        clean,
        model_cfg,
        regime_windows,
        cache,
        config,
        pimodnn_tuning if tuned else None,
    )
    s = result.summary()
    return dg.Output(
        ref,
        metadata={
            **{k: v for k, v in s.items() if isinstance(v, int | float | str | bool)},
            "cached": False,
            "tuned_by": pimodnn_tuning.study if tuned else "not tuned (defaults, [model.fit])",
            "mlflow_run_id": ref.run_id,
            "registered_model": ref.model_name,
            "model_version": ref.version,
            "bundle": dg.MetadataValue.path(str(cache)),
            "loss_curves": dg.MetadataValue.md(
                plots.markdown_image(_loss_png(result), "loss curves")
            ),
        },
    )


def _model_config(
    config: ModelTrainingConfig, fit_table: dict[str, Any], tuned: dict[str, Any] | None = None
) -> Any:
    """The run's settings over the site file's `[model.fit]`, over the tuned settings, over the
    defaults (as `thermopilot fit --tuned` does)."""
    from pipeline.modnn.config import ModelConfig, site_fit_changes

    try:
        changes = dict(tuned or {}) | site_fit_changes(fit_table)
    except ValueError as e:
        raise dg.Failure(f"site file: {e}") from e
    changes |= {"variant": config.variant, "seed": config.seed, "threads": config.threads}
    changes |= {
        k: v for k, v in (("epochs", config.epochs), ("patience", config.patience)) if v is not None
    }
    return ModelConfig(**changes)


def _log_fit(
    mlflow: MlflowResource,
    result: Any,
    clean: pd.DataFrame,
    model_cfg: Any,
    rw: RegimeWindows,
    cache: Path,
    config: ModelTrainingConfig,
    tuning: TuningRef | None = None,
) -> ModelRef:
    """Save the bundle in its cache folder, log and register it (`candidate`), remember it."""
    from pipeline.deploy.registry import set_candidate
    from pipeline.modnn.io import save_bundle
    from pipeline.modnn.provenance import provenance
    from pipeline.modnn.registry import log_and_register

    # what this fit is a function of (its declared upstream, pinned by hash), for MLflow
    prov = provenance(clean, model_cfg, rw.spans)
    record = None if tuning is None else tuning.record()
    if record is not None:
        prov["tuning"] = record
    bundle_dir = save_bundle(result.bundle, cache)
    _copy_current(cache, rw.site)
    ref = log_and_register(
        mlflow.client(),
        result,
        bundle_dir,
        model_name=f"{rw.site}-pimodnn",
        run_name=f"{config.variant}-seed{config.seed}",
        extra_params={
            "site": rw.site,
            "regime_windows": rw.to_dict(),
            "data_sha256": prov["data_sha256"],
            "provenance": prov,
            **({} if record is None else {"tuning": record}),
        },
        artifact_dirs=_tuning_artifacts(tuning),
    )
    ref = dataclasses.replace(ref, tuning=record)
    set_candidate(mlflow.client(), ref.model_name, ref.version)  # every new version
    (cache / "ref.json").write_text(json.dumps(ref.to_dict(), indent=1))
    return ref


def _tuning_artifacts(tuning: TuningRef | None) -> dict[str, Path]:
    """The study's plots and its trial table, logged beside the model they chose."""
    if tuning is None or not Path(tuning.plots_dir).is_dir():
        return {}
    folder = Path(tuning.plots_dir)
    if Path(tuning.result_json).is_file():
        shutil.copy(tuning.result_json, folder / "study.json")
    return {"tuning": folder}


def _copy_current(bundle_dir: Path, site: str) -> None:
    """state/models/SITE/current: the bundle of the latest pimodnn_model, for people to find."""
    current = _model_dir(site) / "current"
    shutil.rmtree(current, ignore_errors=True)
    shutil.copytree(bundle_dir, current, ignore=shutil.ignore_patterns("ref.json"))


def _loss_png(result: Any) -> bytes:
    h = pd.DataFrame([vars(e) for e in result.history])
    fig, ax = plots.figure(8, 2.6, rows=2)
    ax[0, 0].plot(h["epoch"], h["train_loss"], label="train")
    ax[0, 0].plot(h["epoch"], h["val_loss"], label="validation")
    ax[0, 0].set_yscale("log")
    ax[0, 0].axvline(result.best_epoch, color="k", ls=":", label=f"best epoch {result.best_epoch}")
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].set_ylabel("loss")
    ax[1, 0].plot(h["epoch"], h["val_mae_c"], color="tab:green")
    ax[1, 0].set_ylabel("val MAE °C")
    ax[1, 0].set_xlabel("epoch")
    return plots.png_bytes(fig)


def _log_report(mlflow: MlflowResource, ref: ModelRef, data: dict[str, Any], out: Path) -> None:
    client = mlflow.client()
    with client.start_run(run_id=ref.run_id):
        client.log_metrics({k: float(data[k]) for k in REPORT_METRICS})
        client.log_artifacts(str(out), artifact_path="consistency_report")


def _embedded_markdown(md_path: Path, pngs: list[Path]) -> str:
    """The report with its images inlined, so it renders inside the Dagster UI."""
    md = md_path.read_text()
    for p in pngs:
        md = md.replace(f"]({p.name})", f"]({plots.data_uri(p.read_bytes())})")
    return md


@dg.asset(
    group_name="model",
    partitions_def=SITES,
    kinds={"python", "mlflow"},
    description="Accuracy (rolling 24 h MAE/RMSE, error by lead) and physical consistency (TRV of "
    "the -4..+4 kW sweep, sign of dT/du by autograd) on the test span; Markdown + PNG + JSON, "
    "logged to MLflow.",
)
def consistency_report(
    context: dg.AssetExecutionContext,
    site: SiteResource,
    mlflow: MlflowResource,
    clean_15min: CleanTable,
    regime_windows: RegimeWindows,
    pimodnn_model: ModelRef,
) -> dg.Output[dict[str, Any]]:
    from pipeline.consistency.evaluate import evaluate_full
    from pipeline.consistency.report import build_report
    from pipeline.modnn.io import load_bundle

    cfg = site.load(context.partition_key)
    clean = clean_frame(clean_15min)
    bundle = load_bundle(pimodnn_model.bundle_dir)
    ev = evaluate_full(bundle, clean, regime_windows.spans, cfg.model.load_levels_kw)
    out_dir = _model_dir(regime_windows.site) / "report"
    extra = {
        "constrained": bundle.config.constrained,
        "model_version": pimodnn_model.version,
        "mlflow_run_id": pimodnn_model.run_id,
        "regime": regime_windows.regime,
        "tuning": pimodnn_model.tuning,
    }
    data, md_path, pngs = build_report(
        ev, out_dir, mae_threshold_c=cfg.model.mae_threshold_c, extra=extra
    )
    _log_report(mlflow, pimodnn_model, data, out_dir)
    context.log.info(
        f"MAE {data['mae_c']:.3f} °C, TRV {data['trv_ch']:.4g} °C·h, "
        f"wrong sign {data['wrong_sign_fraction']:.3%}"
    )
    from pipeline.consistency.gate import consistency_failures
    from pipeline.deploy.registry import set_production

    why = consistency_failures(data, cfg.model.mae_threshold_c)
    if not why:  # its consistency checks passed: this version is the production zone model
        set_production(mlflow.client(), pimodnn_model.model_name, pimodnn_model.version)
    context.log.info(
        f"version {pimodnn_model.version}: "
        + ("production" if not why else f"not production ({'; '.join(why)})")
    )
    return dg.Output(
        data,
        metadata={
            # to what they mean: 0.1 mK of temperature, 0.01 % of a share (the JSON keeps all)
            **{k: round(float(data[k]), 4) for k in REPORT_METRICS},
            "mae_by_lead_c": dg.MetadataValue.json(data["mae_by_lead_c"]),
            "n_test_windows": int(data["n_test_windows"]),
            "constrained": bool(data["constrained"]),
            "mae_threshold_c": cfg.model.mae_threshold_c,
            "report": dg.MetadataValue.md(_embedded_markdown(md_path, pngs)),
            "report_json": dg.MetadataValue.path(str(out_dir / "report.json")),
        },
    )


@dg.asset(
    group_name="model",
    partitions_def=SITES,
    kinds={"python"},
    description="The paper's four-step guideline (Figure 15) as a verdict: accurate enough, "
    "physically consistent, which prior to add (from the prior-value study's rule importance), "
    "and whether the agent generalises (the closed loop's days outside the training range).",
)
def model_guideline(
    context: dg.AssetExecutionContext,
    consistency_report: dict[str, Any],
    prior_value_study: dict[str, Any],
    controller_evaluation: dict[str, Any],
) -> dg.Output[list[dict[str, str]]]:
    from pipeline.consistency.guideline import guideline, guideline_markdown

    steps = guideline(
        consistency_report,
        consistency_report["mae_threshold_c"],
        prior_value_study.get("ri"),
        controller_evaluation.get("generalisation"),
    )
    for s in steps:
        context.log.info(f"{s['step']}: {s['status']} ({s['why']})")
    return dg.Output(
        steps,
        metadata={
            "verdict": dg.MetadataValue.md(guideline_markdown(steps)),
            **{s["step"]: s["status"] for s in steps},
        },
    )


def _constrained(report: dict[str, Any]) -> bool:
    return bool(report["constrained"])


@dg.asset_check(
    asset=consistency_report,
    blocking=True,
    description="Constrained variants: no temperature response violation at any level pair.",
)
def trv_is_zero(consistency_report: dict[str, Any]) -> dg.AssetCheckResult:
    r = consistency_report
    ok = (not _constrained(r)) or r["trv_ch"] == 0
    return dg.AssetCheckResult(
        passed=bool(ok), metadata={"trv_ch": float(r["trv_ch"]), "constrained": _constrained(r)}
    )


@dg.asset_check(
    asset=consistency_report,
    blocking=True,
    description="Constrained variants: dT[t]/du[s] >= 0 for every s <= t over the test windows.",
)
def dtdu_sign_is_right(consistency_report: dict[str, Any]) -> dg.AssetCheckResult:
    r = consistency_report
    ok = (not _constrained(r)) or r["wrong_sign_fraction"] == 0
    return dg.AssetCheckResult(
        passed=bool(ok),
        metadata={
            "wrong_sign_fraction": float(r["wrong_sign_fraction"]),
            "constrained": _constrained(r),
        },
    )


@dg.asset_check(
    asset=consistency_report,
    blocking=True,
    description="Rolling 24 h MAE under the site's threshold.",
)
def mae_under_threshold(consistency_report: dict[str, Any]) -> dg.AssetCheckResult:
    r = consistency_report
    return dg.AssetCheckResult(
        passed=bool(r["mae_c"] <= r["mae_threshold_c"]),
        metadata={"mae_c": round(float(r["mae_c"]), 4), "threshold_c": float(r["mae_threshold_c"])},
    )


MODEL_CHECKS = [trv_is_zero, dtdu_sign_is_right, mae_under_threshold]

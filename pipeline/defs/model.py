"""Model group: regime_windows -> pimodnn_model (MLflow run + registered version) -> consistency_report.

Assets hand over through files in the state folder (the spans JSON, the model bundle),
so each step can be re-run on its own and inspected by hand.
"""

import json
from pathlib import Path
from typing import Any

import dagster as dg
import pandas as pd

from pipeline import paths, plots
from pipeline.defs.resources import MlflowResource
from pipeline.defs.site_resource import SiteResource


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


@dg.asset(
    group_name="model",
    deps=["clean_15min"],
    kinds={"python"},
    description="Train/validation/test spans of the current regime (declared in the site file or "
    "recorded by the drift sensor), chronological, never crossing a regime boundary or a long gap.",
)
def regime_windows(
    context: dg.AssetExecutionContext, config: RegimeWindowsConfig, site: SiteResource
) -> dg.MaterializeResult:
    from pipeline.modnn.timeline import timeline_png
    from pipeline.modnn.windows import split_spans, window_starts

    cfg = site.load()
    clean = site.clean()
    regime = config.regime or str(clean["regime"].iloc[-1])
    try:
        spans = split_spans(
            clean, config.train_days, config.val_days, config.test_days, regime=regime
        )
    except ValueError as e:
        raise dg.Failure(f"regime {regime!r}: {e}") from e
    windows = {
        s.name: int(len(window_starts(clean, s))) for s in (spans.train, spans.val, spans.test)
    }
    out = {"site": cfg.site.name, "regime": regime, "spans": spans.to_dict(), "windows": windows,
           "days": {"train": config.train_days, "val": config.val_days, "test": config.test_days}}  # fmt: skip
    path = _model_dir(cfg.site.name) / "regime_windows.json"
    path.write_text(json.dumps(out, indent=2))
    context.log.info(f"regime {regime!r}: windows {windows}")
    table = pd.DataFrame(
        [{"span": s.name, "start_utc": str(s.start_ts), "stop_utc": str(s.stop_ts),
          "days": round(s.n_rows / 96, 2), "windows": windows[s.name]}
         for s in (spans.train, spans.val, spans.test)]
    )  # fmt: skip
    return dg.MaterializeResult(
        metadata={
            "regime": regime,
            "regimes_in_data": dg.MetadataValue.json(
                sorted(clean["regime"].astype(str).unique().tolist())
            ),
            "spans": dg.MetadataValue.md(table.to_markdown(index=False)),
            "timeline": dg.MetadataValue.md(
                plots.markdown_image(timeline_png(clean, spans), "timeline")
            ),
            "path": dg.MetadataValue.path(str(path)),
        }
    )


def _spans_from_json(path: Path) -> Any:
    from pipeline.modnn.windows import Spans

    return Spans.from_dict(json.loads(path.read_text())["spans"])


class ModelTrainingConfig(dg.Config):
    variant: str = "pimodnn"
    seed: int = 0
    epochs: int = 200
    patience: int = 10
    threads: int = 1  # one thread beats two for a model this small (benchmarks/)


@dg.asset(
    group_name="model",
    deps=["regime_windows"],
    kinds={"pytorch", "mlflow"},
    description="A PI-ModNN (or an ablation variant) trained on the regime's training span with "
    "early stopping on its validation span; logged to MLflow and registered as <site>-pimodnn.",
)
def pimodnn_model(
    context: dg.AssetExecutionContext,
    config: ModelTrainingConfig,
    site: SiteResource,
    mlflow: MlflowResource,
) -> dg.MaterializeResult:
    from pipeline.modnn.config import ModelConfig
    from pipeline.modnn.io import save_bundle
    from pipeline.modnn.registry import log_and_register
    from pipeline.modnn.train import fit, format_progress

    cfg = site.load()
    clean = site.clean()
    windows_path = _model_dir(cfg.site.name) / "regime_windows.json"
    spans = _spans_from_json(windows_path)
    model_cfg = ModelConfig(
        variant=config.variant, seed=config.seed, epochs=config.epochs,  # type: ignore[arg-type]
        patience=config.patience, threads=config.threads,
    )  # fmt: skip
    result = fit(
        clean, spans, model_cfg,
        progress=lambda stats, eta: context.log.info(format_progress(stats, eta, model_cfg.epochs)),
    )  # fmt: skip
    bundle_dir = save_bundle(result.bundle, _model_dir(cfg.site.name) / "current")
    registered = log_and_register(
        mlflow.client(), result, bundle_dir, model_name=f"{cfg.site.name}-pimodnn",
        run_name=f"{config.variant}-seed{config.seed}",
        extra_params={"site": cfg.site.name, "regime_windows": windows_path.read_text()},
    )  # fmt: skip
    (bundle_dir / "mlflow.json").write_text(json.dumps(registered, indent=2))
    s = result.summary()
    return dg.MaterializeResult(
        metadata={
            **{k: v for k, v in s.items() if isinstance(v, int | float | str | bool)},
            "mlflow_run_id": registered["run_id"],
            "registered_model": registered["model_name"],
            "model_version": registered["version"],
            "bundle": dg.MetadataValue.path(str(bundle_dir)),
            "loss_curves": dg.MetadataValue.md(
                plots.markdown_image(_loss_png(result), "loss curves")
            ),
        }
    )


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


@dg.asset(
    group_name="model",
    deps=["pimodnn_model"],
    kinds={"python", "mlflow"},
    description="Accuracy (rolling 24 h MAE/RMSE, error by lead) and physical consistency (TRV of the "
    "-4..+4 kW sweep, sign of dT/du by autograd) on the test span; Markdown + PNG + JSON, logged to MLflow.",
)
def consistency_report(
    context: dg.AssetExecutionContext, site: SiteResource, mlflow: MlflowResource
) -> dg.MaterializeResult:
    from pipeline.consistency.evaluate import evaluate_full
    from pipeline.consistency.report import build_report
    from pipeline.modnn.io import load_bundle

    cfg = site.load()
    clean = site.clean()
    model_dir = _model_dir(cfg.site.name)
    spans = _spans_from_json(model_dir / "regime_windows.json")
    bundle = load_bundle(model_dir / "current")
    registered = json.loads((model_dir / "current" / "mlflow.json").read_text())
    ev = evaluate_full(bundle, clean, spans, cfg.model.load_levels_kw)
    out_dir = model_dir / "report"
    study_json = paths.state_dir() / "study" / cfg.site.name / "report" / "study.json"
    study_ri = json.loads(study_json.read_text())["ri"] if study_json.exists() else None
    extra = {"constrained": bundle.config.constrained, "model_version": registered["version"],
             "mlflow_run_id": registered["run_id"]}  # fmt: skip
    data, md_path, pngs = build_report(
        ev, out_dir, mae_threshold_c=cfg.model.mae_threshold_c, study_ri=study_ri, extra=extra
    )
    client = mlflow.client()
    with client.start_run(run_id=registered["run_id"]):
        client.log_metrics({k: float(v) for k, v in data.items()
                            if k in ("mae_c", "rmse_c", "trv_ch", "trv_plus_ch", "trv_minus_ch",
                                     "wrong_sign_fraction")})  # fmt: skip
        client.log_artifacts(str(out_dir), artifact_path="consistency_report")
    md = md_path.read_text()
    for p in pngs:  # embed the images so the report renders inside the Dagster UI
        md = md.replace(f"]({p.name})", f"]({plots.data_uri(p.read_bytes())})")
    context.log.info(f"MAE {data['mae_c']:.3f} °C, TRV {data['trv_ch']:.4g} °C·h, "
                     f"wrong sign {data['wrong_sign_fraction']:.3%}")  # fmt: skip
    return dg.MaterializeResult(
        metadata={
            "mae_c": float(data["mae_c"]),
            "rmse_c": float(data["rmse_c"]),
            "mae_by_lead_c": dg.MetadataValue.json(data["mae_by_lead_c"]),
            "trv_ch": float(data["trv_ch"]),
            "trv_plus_ch": float(data["trv_plus_ch"]),
            "trv_minus_ch": float(data["trv_minus_ch"]),
            "wrong_sign_fraction": float(data["wrong_sign_fraction"]),
            "n_test_windows": int(data["n_test_windows"]),
            "constrained": bool(data["constrained"]),
            "mae_threshold_c": cfg.model.mae_threshold_c,
            "report": dg.MetadataValue.md(md),
            "report_json": dg.MetadataValue.path(str(out_dir / "report.json")),
        }
    )


def _report_json(site: SiteResource) -> dict[str, Any]:
    return json.loads((_model_dir(site.load().site.name) / "report" / "report.json").read_text())


@dg.asset_check(asset=consistency_report, blocking=True,
                description="Constrained variants: no temperature response violation at any level pair.")  # fmt: skip
def trv_is_zero(site: SiteResource) -> dg.AssetCheckResult:
    r = _report_json(site)
    ok = (not r["constrained"]) or r["trv_ch"] == 0
    return dg.AssetCheckResult(
        passed=bool(ok), metadata={"trv_ch": float(r["trv_ch"]), "constrained": r["constrained"]}
    )


@dg.asset_check(asset=consistency_report, blocking=True,
                description="Constrained variants: dT[t]/du[s] >= 0 for every s <= t over the test windows.")  # fmt: skip
def dtdu_sign_is_right(site: SiteResource) -> dg.AssetCheckResult:
    r = _report_json(site)
    ok = (not r["constrained"]) or r["wrong_sign_fraction"] == 0
    return dg.AssetCheckResult(
        passed=bool(ok),
        metadata={
            "wrong_sign_fraction": float(r["wrong_sign_fraction"]),
            "constrained": r["constrained"],
        },
    )


@dg.asset_check(
    asset=consistency_report,
    blocking=True,
    description="Rolling 24 h MAE under the site's threshold.",
)
def mae_under_threshold(site: SiteResource) -> dg.AssetCheckResult:
    r = _report_json(site)
    return dg.AssetCheckResult(
        passed=bool(r["mae_c"] <= r["mae_threshold_c"]),
        metadata={"mae_c": float(r["mae_c"]), "threshold_c": float(r["mae_threshold_c"])},
    )


MODEL_CHECKS = [trv_is_zero, dtdu_sign_is_right, mae_under_threshold]

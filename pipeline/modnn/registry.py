"""Log a fitted model to MLflow and register it: parameters, per-epoch losses, final numbers,
and the model as a pyfunc "model from code" (mlflow_model.py) over the bundle artifact
(state_dict + JSON), with an input signature: physical units in, °C out. No pickle."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from pipeline.modnn.io import ZoneModel
from pipeline.modnn.model_ref import ModelRef
from pipeline.modnn.train import FitResult

SUMMARY_METRICS = (
    "epochs",
    "best_epoch",
    "train_seconds",
    "seconds_per_epoch",
    "train_windows_per_second",
)


def log_and_register(
    mlflow: Any,
    result: FitResult,
    bundle_dir: Path,
    model_name: str,
    run_name: str,
    extra_params: dict[str, Any] | None = None,
    artifact_dirs: dict[str, Path] | None = None,
) -> ModelRef:
    """Log `result` in a new run of the active experiment and register a version of `model_name`."""
    from mlflow.models import infer_signature

    cfg = result.bundle.config
    zone = ZoneModel(result.bundle).eval()
    example = zone.example_input(2)
    with torch.no_grad():
        out = zone(example)
    signature = infer_signature(example.numpy(), out.numpy())
    with mlflow.start_run(run_name=run_name) as run:
        params = {**cfg.to_dict(), **(extra_params or {})}
        mlflow.log_params({k: str(v)[:6000] for k, v in params.items()})
        for e in result.history:
            epoch_metrics = {"train_loss": e.train_loss, "val_loss": e.val_loss}
            epoch_metrics |= {"val_mae_c": e.val_mae_c, "epoch_seconds": e.seconds}
            mlflow.log_metrics(epoch_metrics, step=e.epoch)
        s = result.summary()
        mlflow.log_metrics({k: float(s[k]) for k in SUMMARY_METRICS})
        best = (
            next(e for e in result.history if e.epoch == result.best_epoch)
            if result.best_epoch
            else None
        )
        if best is not None:
            mlflow.log_metrics({"best_val_loss": best.val_loss, "best_val_mae_c": best.val_mae_c})
        mlflow.log_artifacts(str(bundle_dir), artifact_path="bundle")
        for where, folder in (artifact_dirs or {}).items():  # e.g. the tuning study's plots
            mlflow.log_artifacts(str(folder), artifact_path=where)
        mlflow.set_tags({"variant": cfg.variant, "constrained": str(cfg.constrained)})
        info = mlflow.pyfunc.log_model(
            name="model",
            python_model=str(Path(__file__).with_name("mlflow_model.py")),
            artifacts={"bundle": str(bundle_dir)},
            signature=signature,
            input_example=example.numpy(),
            registered_model_name=model_name,
        )
    version = str(info.registered_model_version)
    client = mlflow.MlflowClient()
    client.set_model_version_tag(model_name, version, "variant", cfg.variant)
    client.set_model_version_tag(model_name, version, "constrained", str(cfg.constrained))
    return ModelRef(
        run_id=run.info.run_id,
        model_name=model_name,
        version=version,
        model_uri=info.model_uri,
        bundle_dir=str(bundle_dir),
        variant=cfg.variant,
        constrained=cfg.constrained,
    )

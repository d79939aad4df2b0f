"""MLflow set-up shared by the CLI and the Dagster resource (SQLite tracking + registry by default)."""

from __future__ import annotations

from typing import Any

from pipeline import paths


def configure_mlflow(tracking_uri: str = "", experiment: str = "thermopilot") -> Any:
    """Point mlflow at the store, create the experiment if needed, and return the module."""
    import mlflow  # heavy: imported only when tracking is used

    uri = tracking_uri or paths.mlflow_tracking_uri()
    mlflow.set_tracking_uri(uri)
    mlflow.set_registry_uri(uri)
    if mlflow.get_experiment_by_name(experiment) is None:
        mlflow.create_experiment(experiment, artifact_location=paths.mlflow_artifact_root())
    mlflow.set_experiment(experiment)
    return mlflow

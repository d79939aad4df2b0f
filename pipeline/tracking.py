"""MLflow set-up shared by the CLI and the Dagster resource (SQLite tracking + registry by default)."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

from pipeline import paths

# MLflow 3 opens an experiment without this tag in its GenAI view (traces, evaluations); ours
# is classic model development: runs, metrics, models
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}


def configure_mlflow(tracking_uri: str = "", experiment: str = "thermopilot") -> Any:
    """Point mlflow at the store, create the experiment if needed, and return the module."""
    import mlflow  # heavy: imported only when tracking is used

    uri = tracking_uri or paths.mlflow_tracking_uri()
    mlflow.set_tracking_uri(uri)
    mlflow.set_registry_uri(uri)
    found = mlflow.get_experiment_by_name(experiment)
    if found is None:
        mlflow.create_experiment(
            experiment, artifact_location=paths.mlflow_artifact_root(), tags=EXPERIMENT_KIND
        )
    elif any(found.tags.get(k) != v for k, v in EXPERIMENT_KIND.items()):
        for k, v in EXPERIMENT_KIND.items():  # an experiment made by an earlier build
            mlflow.MlflowClient().set_experiment_tag(found.experiment_id, k, v)
    mlflow.set_experiment(experiment)
    return mlflow


@contextlib.contextmanager
def run_spanning(
    mlflow: Any, experiment: str, run_name: str, seconds: float, nested: bool = False
) -> Iterator[Any]:
    """An active run of `experiment` that started `seconds` ago: the work is logged after it
    is done, and the run's duration in the UI is the work's (a run opened only to log would
    show a second). With `nested`, a child of the active run."""
    client = mlflow.MlflowClient()
    found = mlflow.get_experiment_by_name(experiment)
    tags = {}
    if nested and (parent := mlflow.active_run()) is not None:
        tags["mlflow.parentRunId"] = parent.info.run_id
    start_ms = int((time.time() - max(float(seconds), 0.0)) * 1000)
    run = client.create_run(found.experiment_id, start_time=start_ms, tags=tags, run_name=run_name)
    with mlflow.start_run(run_id=run.info.run_id, nested=nested) as active:
        yield active

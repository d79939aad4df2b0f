"""MLflow "model from code" for a controller bundle (no pickle): the bundle folder is the
artifact, loading is `load_controller`; predict takes a frame of observations (columns: the
site-file roles and `timestamp`) and returns one row of setpoints per observation."""

from __future__ import annotations

from typing import Any

import pandas as pd
from mlflow.models import set_model
from mlflow.pyfunc import PythonModel

from pipeline.deploy.runtime import load_controller


class ControllerModel(PythonModel):
    def load_context(self, context: Any) -> None:
        self.controller = load_controller(context.artifacts["bundle"])

    def predict(self, context: Any, model_input: pd.DataFrame, params: Any = None) -> pd.DataFrame:
        rows = [self.controller.act(dict(r)) for r in model_input.to_dict(orient="records")]
        keep = ("supply_airflow_m3s", "outdoor_airflow_m3s", "supply_temp_c", "decided_by")
        return pd.DataFrame(
            [{k: r[k] for k in keep} | {"reasons": "; ".join(r["reasons"])} for r in rows]
        )


set_model(ControllerModel())

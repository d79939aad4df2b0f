"""The zone model as an MLflow "model from code": this file is the model definition, the
weights are the bundle artifact (state_dict loaded with weights_only=True + JSON). Nothing is
pickled, so loading a registered version never runs code stored in the registry.

Input: float32 windows (N, 192, 7) in physical units, columns `windows.FEATURES`
(zone °C, load W, outdoor °C, solar W/m², occupancy, tod sin, tod cos); output (N, 96) °C.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from mlflow.models import set_model
from mlflow.pyfunc import PythonModel


class ZoneModelPyfunc(PythonModel):
    def load_context(self, context: Any) -> None:
        from pipeline.modnn.io import ZoneModel, load_bundle

        self.zone = ZoneModel(load_bundle(context.artifacts["bundle"])).eval()

    # No type hints on predict: MLflow would read them as a schema; the signature logged
    # with the model is the schema.
    def predict(self, context, model_input, params=None):  # type: ignore[no-untyped-def]
        import torch

        x = torch.as_tensor(np.asarray(model_input, dtype=np.float32))
        with torch.no_grad():
            return self.zone(x).numpy()


set_model(ZoneModelPyfunc())

"""Save and load a model bundle: state_dict (torch.save) + JSON config and scaler. No pickle.

`ZoneModel` wraps a bundle as a plain `nn.Module` in physical units for `mlflow.pytorch.log_model`:
input (N, L, 7) float32 windows in degC / W / W/m2 / count / tod (columns `windows.FEATURES`),
output (N, decoder_len) predicted zone temperature in degC. `example_input()` gives one.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import Tensor, nn

from pipeline.modnn.config import ModelConfig
from pipeline.modnn.model import build_model
from pipeline.modnn.train import ModelBundle
from pipeline.modnn.windows import FEATURES, OCC, SOLAR, T_OUT, Scaler, U, X

WEIGHTS, META = "model_state.pt", "model.json"


def save_bundle(bundle: ModelBundle, directory: str | Path) -> Path:
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    torch.save(bundle.model.state_dict(), d / WEIGHTS)
    meta = {
        "config": bundle.config.to_dict(),
        "scaler": bundle.scaler.to_dict(),
        "features": list(FEATURES),
    }
    (d / META).write_text(json.dumps(meta, indent=2))
    return d


def load_bundle(directory: str | Path) -> ModelBundle:
    d = Path(directory)
    meta = json.loads((d / META).read_text())
    cfg = ModelConfig.from_dict(meta["config"])
    model = build_model(cfg)
    model.load_state_dict(torch.load(d / WEIGHTS, weights_only=True, map_location="cpu"))
    model.eval()
    return ModelBundle(model, cfg, Scaler.from_dict(meta["scaler"]))


class ZoneModel(nn.Module):
    """A bundle in physical units: (N, L, 7) windows -> (N, decoder_len) degC."""

    scale: Tensor
    shift: Tensor

    def __init__(self, bundle: ModelBundle):
        super().__init__()
        self.core = bundle.model
        sc = bundle.scaler
        # Per-feature affine map to model units (load: multiplicative only, so 0 W stays 0).
        scale = torch.ones(len(FEATURES))
        shift = torch.zeros(len(FEATURES))
        for col in (X, T_OUT):
            scale[col], shift[col] = 1.0 / sc.temp_std, -sc.temp_mean / sc.temp_std
        scale[U], scale[SOLAR], scale[OCC] = (
            1.0 / sc.load_scale_w,
            1.0 / sc.solar_scale,
            1.0 / sc.occ_scale,
        )
        self.register_buffer("scale", scale)
        self.register_buffer("shift", shift)
        self.temp_mean, self.temp_std = sc.temp_mean, sc.temp_std
        self.window_len = bundle.config.window_len

    def forward(self, windows: Tensor) -> Tensor:
        z = windows * self.scale + self.shift
        return self.core(z) * self.temp_std + self.temp_mean

    def example_input(self, n: int = 2) -> Tensor:
        """A plausible input batch (22 degC zone, 2 kW cooling), e.g. for an MLflow signature."""
        w = torch.zeros(n, self.window_len, len(FEATURES))
        w[..., X], w[..., U], w[..., T_OUT] = 22.0, -2000.0, 25.0
        w[..., FEATURES.index("tod_cos")] = 1.0  # midnight
        return w

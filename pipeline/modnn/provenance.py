"""What a fit is a function of: the data's hash, the spans, the configuration, the library
versions, the thread count and which step loop ran. Recorded beside every fit's numbers, so
two results can be compared (or told apart) without re-running them."""

from __future__ import annotations

import hashlib
import platform
from importlib import metadata
from typing import Any

import pandas as pd

from pipeline.modnn.config import ModelConfig

_LIBRARIES = ("torch", "numpy", "pandas", "thermopilot")


def data_hash(clean: pd.DataFrame) -> str:
    """Content hash of a clean table (values and column order; not the index)."""
    h = hashlib.sha256(pd.util.hash_pandas_object(clean, index=False).to_numpy().tobytes())
    return h.hexdigest()[:20]


def library_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in _LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def provenance(clean: pd.DataFrame, cfg: ModelConfig, spans: Any) -> dict[str, Any]:
    from pipeline.modnn import rollout

    return {
        "data_sha256": data_hash(clean),
        "data_rows": len(clean),
        "spans": spans.to_dict(),
        "config": cfg.to_dict(),
        "versions": library_versions(),
        "threads": cfg.threads,
        "step_loop": "c" if rollout.available() else "torch",
        "machine": platform.machine(),
    }

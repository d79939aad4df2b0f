"""What the control assets hand on (light: no torch, so the code location can name them)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Any


def config_key(*parts: Any) -> str:
    """A stable cache key of JSON-able parts (configuration, data hashes, model versions)."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class EnsembleRef:
    """The PI-ModNNs the agent trains in: member 0 is the registered model; every member
    passed the consistency gate (TRV 0, no wrong sign, MAE under the site's threshold)."""

    bundle_dirs: list[str]
    seeds: list[int]
    metrics: list[dict[str, Any]]
    rejected: list[dict[str, Any]] = field(default_factory=list)
    model_versions: list[str] = field(default_factory=list)
    key: str = ""
    # the members fitted by this build (not taken from the cache): seed, seconds and metrics,
    # for their MLflow runs
    trained: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EnsembleRef:
        return cls(**d)


@dataclass(frozen=True)
class AgentRef:
    """A trained SAC agent: its SB3 zip, settings, learning curve and the MLflow run."""

    path: str
    key: str
    config: dict[str, Any]
    reward_weights: dict[str, Any]
    curve: list[dict[str, Any]]
    term_scales: dict[str, dict[str, float]]
    train_seconds: float
    mlflow_run_id: str = ""
    cached: bool = False
    # the checkpoint that shipped: the best on the held-out (validation-day) episodes
    checkpoint: dict[str, Any] | None = None
    threads: int = 0
    threads_why: str = ""
    # the `teacher` prior's settings, searched in the model (control/teacher.py), and its table
    teacher: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AgentRef:
        return cls(**d)

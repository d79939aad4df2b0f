"""A registered model version and the bundle it was logged from: what `pimodnn_model` hands
on. Light on purpose (no torch), so the Dagster code location can name the type at load."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class ModelRef:
    """A registered model version and the bundle on disk it was logged from."""

    run_id: str
    model_name: str
    version: str
    model_uri: str
    bundle_dir: str = ""
    variant: str = ""
    constrained: bool = True
    tuning: dict[str, Any] | None = None  # the study its settings came from (TuningRef.record)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelRef:
        return cls(**d)

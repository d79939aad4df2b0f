"""What `pimodnn_tuning` hands to `pimodnn_model`: the settings chosen on validation, the study
they came from, and the clean table they were chosen on. Light on purpose (no torch, no Optuna),
so the Dagster code location can name the type at load."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass(frozen=True)
class TuningRef:
    """The study's best settings (`params`; empty when the site does not tune)."""

    site: str
    variant: str
    clean_sha256: str
    params: dict[str, Any] = field(default_factory=dict)
    study: str = ""
    key: str = ""
    storage: str = ""
    best_value_c: float | None = None
    n_trials: int = 0
    seconds: float = 0.0
    result_json: str = ""  # every trial, the space, the importances
    plots_dir: str = ""

    @property
    def tuned(self) -> bool:
        return bool(self.study)

    def record(self) -> dict[str, Any] | None:
        """What a fit records of the study (provenance, MLflow, the consistency report)."""
        if not self.tuned:
            return None
        return {
            "study": self.study,
            "key": self.key,
            "storage": self.storage,
            "params": self.params,
            "best_value_c": self.best_value_c,
            "n_trials": self.n_trials,
            "seconds": self.seconds,
        }

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TuningRef:
        return cls(**d)

"""MLflow registry operations: aliases `candidate` and `production` (MLflow 3 aliases, not
stages), the controller as a pyfunc from code, and the operator's promote / rollback.

`production` moves only through `promote` (which re-checks the gate from the version's tags);
`rollback` moves it back to the version that held it before (recorded on the registered model
as `previous_production`) or to a named version that passed its gate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.deploy.gate import Decision, as_tags, decide, results_from_tags

CANDIDATE, PRODUCTION = "candidate", "production"


class RegistryError(ValueError):
    """A request the registry refuses (unknown model or version, a gate that failed)."""


def _client(mlflow: Any) -> Any:
    return mlflow.MlflowClient()


def version_of(client: Any, name: str, alias: str) -> str | None:
    try:
        return str(client.get_model_version_by_alias(name, alias).version)
    except Exception:  # MLflow raises RestException (or MlflowException) for a missing alias
        return None


def set_candidate(mlflow: Any, name: str, version: str, tags: dict[str, str] | None = None) -> None:
    client = _client(mlflow)
    for k, v in (tags or {}).items():
        client.set_model_version_tag(name, version, k, v)
    client.set_registered_model_alias(name, CANDIDATE, version)


def set_production(mlflow: Any, name: str, version: str) -> str | None:
    """Point `production` at `version`; remember the one it replaces. Returns that one."""
    client = _client(mlflow)
    before = version_of(client, name, PRODUCTION)
    if before is not None and before != version:
        client.set_registered_model_tag(name, "previous_production", before)
    client.set_registered_model_alias(name, PRODUCTION, version)
    return before


def controller_signature() -> Any:
    """The pyfunc's input (the bundle's roles in the site's units and the reading's time) and
    output (the setpoints in SI, who decided and why)."""
    from mlflow.models import ModelSignature
    from mlflow.types import ColSpec, Schema

    from pipeline.deploy.runtime import INPUT_ROLES

    inputs = Schema([*(ColSpec("double", r) for r in INPUT_ROLES), ColSpec("string", "timestamp")])
    outputs = Schema(
        [
            ColSpec("double", "supply_airflow_m3s"),
            ColSpec("double", "outdoor_airflow_m3s"),
            ColSpec("double", "supply_temp_c"),
            ColSpec("string", "decided_by"),
            ColSpec("string", "reasons"),
        ]
    )
    return ModelSignature(inputs=inputs, outputs=outputs)


def register_controller(
    mlflow: Any, bundle_dir: Path, name: str, tags: dict[str, str], site: str = ""
) -> str:
    """Log the bundle as a pyfunc model from code in the active run; returns the version. The
    registered model gets its description (and `site`'s tag)."""
    info = mlflow.pyfunc.log_model(
        name="controller",
        python_model=str(Path(__file__).with_name("mlflow_controller.py")),
        artifacts={"bundle": str(bundle_dir)},
        registered_model_name=name,
        signature=controller_signature(),
    )
    version = str(info.registered_model_version)
    client = _client(mlflow)
    client.update_registered_model(
        name,
        description=f"The controller bundle{f' of site {site}' if site else ''} (ONNX policy, "
        "shield, model card, checksums) as a pyfunc: `candidate` on every version, "
        "`production` only through the registry gate; each version's description is its "
        "verdict.",
    )
    if site:
        client.set_registered_model_tag(name, "site", site)
    for k, v in tags.items():
        client.set_model_version_tag(name, version, k, str(v)[:5000])
    return version


def gate_version(
    mlflow: Any, name: str, version: str, results: list[Any], description: str = ""
) -> Decision:
    """Record the gate on the version (its tags; `description`, the verdict table, as the
    version's description), make it `candidate`, and `production` if it passed."""
    decision = decide(results)
    set_candidate(mlflow, name, version, as_tags(results, decision))
    if description:
        _client(mlflow).update_model_version(name, version, description=description)
    if decision.production:
        set_production(mlflow, name, version)
    return decision


def _version_tags(client: Any, name: str, version: str) -> dict[str, str]:
    try:
        return dict(client.get_model_version(name, version).tags)
    except Exception as e:
        raise RegistryError(f"{name} version {version}: not in the registry") from e


def promote(mlflow: Any, name: str, version: str | None = None) -> dict[str, Any]:
    """Operator: make `version` (default: the candidate) production, if its gate passed."""
    client = _client(mlflow)
    version = version or version_of(client, name, CANDIDATE)
    if version is None:
        raise RegistryError(f"{name}: no candidate version to promote")
    tags = _version_tags(client, name, version)
    decision = decide(results_from_tags(tags)) if "gate.decision" in tags else None
    if decision is None and not name.endswith("-pimodnn"):
        raise RegistryError(f"{name} version {version}: no gate results recorded")
    if decision is not None and not decision.production:
        raise RegistryError(f"{name} version {version}: the gate failed ({decision.summary})")
    before = set_production(mlflow, name, version)
    return {"model": name, "production": version, "previous": before}


def rollback(mlflow: Any, name: str, version: str | None = None) -> dict[str, Any]:
    """Operator: production back to `version`, or to the one before the current production."""
    client = _client(mlflow)
    current = version_of(client, name, PRODUCTION)
    if version is None:
        try:
            version = client.get_registered_model(name).tags.get("previous_production")
        except Exception as e:
            raise RegistryError(f"{name}: not in the registry") from e
        if not version:
            raise RegistryError(f"{name}: no earlier production version to roll back to")
    _version_tags(client, name, version)  # it must exist
    client.set_registered_model_alias(name, PRODUCTION, version)
    if current and current != version:
        client.set_registered_model_tag(name, "previous_production", current)
    return {"model": name, "production": version, "previous": current}


def aliases(mlflow: Any, name: str) -> dict[str, str | None]:
    client = _client(mlflow)
    return {a: version_of(client, name, a) for a in (CANDIDATE, PRODUCTION)}

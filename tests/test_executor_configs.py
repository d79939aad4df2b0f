"""The shipped scale-out configuration files parse and satisfy the real schemas: the instance
on Postgres, the multiprocess / Celery / Kubernetes executors' run config, and the Helm
values (not deployed here: no cluster). Fast: no server is started."""

from __future__ import annotations

import re
import shutil
import tomllib
from pathlib import Path
from typing import Any

import dagster as dg
import pytest
import yaml

from pipeline.paths import PROJECT_ROOT
from tests.executor_jobs import load_run_config, probe_celery_job, probe_multiprocess_job

CONFIG = PROJECT_ROOT / "config"
EXECUTORS = CONFIG / "executors"
HELM_VALUES = PROJECT_ROOT / "deploy" / "helm" / "values.yaml"


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _executor_config(validated: dict[str, Any]) -> dict[str, Any]:
    """The executor's resolved config (Dagster keys it by the executor's name)."""
    (config,) = validated["execution"].values()
    return dict(config)


def _instance_config(tmp_path: Path, source: Path | dict[str, Any]) -> dict[str, Any]:
    """The instance config as Dagster validates it when it loads dagster.yaml (no connection)."""
    from dagster._core.instance.config import dagster_instance_config

    tmp_path.mkdir(parents=True, exist_ok=True)
    target = tmp_path / "dagster.yaml"
    if isinstance(source, Path):
        shutil.copyfile(source, target)
    else:
        target.write_text(yaml.safe_dump(source), encoding="utf-8")
    config, _ = dagster_instance_config(str(tmp_path))
    return dict(config)


def test_postgres_instance_config_validates(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tests.pg_server import PG_ENV_DEFAULTS

    for k, v in PG_ENV_DEFAULTS.items():
        monkeypatch.setenv(k, v)
    config = _instance_config(tmp_path, CONFIG / "dagster-postgres.yaml")
    pg = config["storage"]["postgres"]["postgres_db"]
    assert set(pg) >= {"hostname", "port", "username", "password", "db_name"}
    assert pg["hostname"] == {"env": "THERMOPILOT_PG_HOST"}
    assert config["concurrency"]["pools"]["default_limit"] >= 1
    assert config["concurrency"]["runs"]["max_concurrent_runs"] > 1  # Postgres: runs side by side


def test_multiprocess_run_config_validates() -> None:
    run_config = load_run_config(EXECUTORS / "multiprocess.yaml")
    ex = _executor_config(dg.validate_run_config(probe_multiprocess_job(), run_config))
    assert ex["max_concurrent"] == 2
    assert {t["key"] for t in ex["tag_concurrency_limits"]} == {
        "thermopilot/warehouse",
        "thermopilot/heavy",
    }
    assert "forkserver" in ex["start_method"]


def test_celery_run_config_validates_and_reads_the_broker_from_the_environment(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dagster_celery.cli import get_validated_config

    monkeypatch.setenv("THERMOPILOT_CELERY_BROKER", "redis://127.0.0.1:6390/0")
    monkeypatch.setenv("THERMOPILOT_CELERY_BACKEND", "redis://127.0.0.1:6390/1")
    run_config = load_run_config(EXECUTORS / "celery.yaml")
    dg.validate_run_config(probe_celery_job(), run_config)
    # the worker reads the same file (`dagster-celery worker start -y`)
    worker = get_validated_config(str(EXECUTORS / "celery.yaml"))
    assert worker["broker"] == "redis://127.0.0.1:6390/0"
    assert worker["backend"] == "redis://127.0.0.1:6390/1"
    assert worker["config_source"]["worker_prefetch_multiplier"] == 1


def test_k8s_job_executor_run_config_validates() -> None:
    from dagster_k8s import k8s_job_executor

    @dg.asset
    def one() -> int:
        return 1

    job = dg.Definitions(
        assets=[one],
        jobs=[dg.define_asset_job("k8s_probe", selection=[one], executor_def=k8s_job_executor)],
    ).resolve_job_def("k8s_probe")
    run_config = load_run_config(EXECUTORS / "k8s_job.yaml")
    ex = _executor_config(dg.validate_run_config(job, run_config))
    assert ex["max_concurrent"] >= 2 and ex["job_namespace"] == "thermopilot"


def test_helm_values_have_the_keys_the_chart_reads(tmp_path: Path) -> None:
    from dagster_k8s import K8sRunLauncher

    values = yaml.safe_load(HELM_VALUES.read_text(encoding="utf-8"))
    # the code location: the project's module, as in pyproject's [tool.dagster]
    module = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["tool"]["dagster"][
        "module_name"
    ]
    user = values["dagster-user-deployments"]
    assert user["enabled"] is True and len(user["deployments"]) == 1
    dep = user["deployments"][0]
    assert {"name", "image", "port", "dagsterApiGrpcArgs"} <= set(dep)
    assert dep["dagsterApiGrpcArgs"] == ["--module-name", module]
    assert {"repository", "tag", "pullPolicy"} <= set(dep["image"])
    # runs as Kubernetes Jobs; every launcher key is one K8sRunLauncher knows
    launcher = values["runLauncher"]
    assert launcher["type"] == "K8sRunLauncher"
    k8s = launcher["config"]["k8sRunLauncher"]
    known = set(K8sRunLauncher.config_type().keys())
    assert {_snake(k) for k in k8s} <= known, {_snake(k) for k in k8s} - known
    assert k8s["jobNamespace"] == "thermopilot"
    # storage on an external Postgres: the instance the chart renders from these values
    pg = values["postgresql"]
    assert pg["enabled"] is False
    assert {
        "postgresqlHost",
        "postgresqlUsername",
        "postgresqlPassword",
        "postgresqlDatabase",
        "postgresqlParams",
        "service",
    } <= set(pg)
    assert isinstance(pg["service"]["port"], int)
    assert values["global"]["postgresqlSecretName"]
    rendered = {
        "storage": {
            "postgres": {
                "postgres_db": {
                    "username": pg["postgresqlUsername"],
                    "password": {"env": "DAGSTER_PG_PASSWORD"},
                    "hostname": pg["postgresqlHost"],
                    "db_name": pg["postgresqlDatabase"],
                    "port": pg["service"]["port"],
                    "params": pg["postgresqlParams"],
                }
            }
        },
        "run_launcher": {
            "module": "dagster_k8s",
            "class": "K8sRunLauncher",
            "config": {
                "job_namespace": k8s["jobNamespace"],
                "load_incluster_config": k8s["loadInclusterConfig"],
                "env_vars": k8s["envVars"],
                "env_secrets": [s["name"] for s in k8s["envSecrets"]],
                "image_pull_policy": k8s["imagePullPolicy"],
            },
        },
    }
    config = _instance_config(tmp_path, rendered)
    assert config["run_launcher"]["class"] == "K8sRunLauncher"
    # the queue and the pools: several sites at once, one writer per warehouse
    daemon = values["dagsterDaemon"]
    assert daemon["enabled"] is True
    assert daemon["runCoordinator"]["type"] == "QueuedRunCoordinator"
    queued = daemon["runCoordinator"]["config"]["queuedRunCoordinator"]
    assert queued["maxConcurrentRuns"] > 1
    assert values["concurrency"]["pools"]["defaultLimit"] == 1
    # Celery and its brokers are off in this deployment (the Kubernetes path)
    assert not values["rabbitmq"]["enabled"] and not values["redis"]["enabled"]
    # the executor's secrets are the deployment's
    k8s_job = load_run_config(EXECUTORS / "k8s_job.yaml")["execution"]["config"]
    assert set(k8s_job["env_secrets"]) <= {s["name"] for s in k8s["envSecrets"]}

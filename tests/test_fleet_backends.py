"""The fleet for real, twice: two virtual sites through the whole chain (`thermopilot fleet
demo --profile smoke`: the daemon's run queue, one fleet_job run per site partition on the
multiprocess executor), once on a real PostgreSQL server (Dagster's storage, and MLflow's
behind `mlflow server`) started by the test, once on SQLite. The runs, materialisations and
registry versions are read back from Postgres; both backends give the same metrics."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from pipeline.fleet.summary import COLUMNS
from pipeline.paths import PROJECT_ROOT
from tests.pg_server import PgServer, mlflow_server, pg_server  # noqa: F401 - fixtures

# what the same seeds must reproduce exactly on either backend: the fleet table but for the
# run's own times and what depends on them
METRICS = tuple(
    c for c in COLUMNS if c not in {"controller_production", "last_retrain_utc", "drift"}
)


def _fleet_demo(root: Path, dagster_yaml: Path, env: dict[str, str]) -> dict[str, Any]:
    home = root / "dagster_home"
    home.mkdir(parents=True)
    shutil.copy(dagster_yaml, home / "dagster.yaml")
    out = root / "fleet.json"
    run_env = {
        k: v
        for k, v in os.environ.items()
        if k not in {"THERMOPILOT_SITE", "THERMOPILOT_SITES_DIR", "MLFLOW_TRACKING_URI"}
    }
    run_env |= {"DAGSTER_HOME": str(home), "THERMOPILOT_STATE": str(root / "state")} | env
    thermopilot = Path(sys.executable).with_name("thermopilot")
    cmd = [str(thermopilot), "fleet", "demo", "--sites", "2", "--profile", "smoke"]
    done = subprocess.run(
        [*cmd, "--json", str(out), "--timeout", "12"],
        cwd=PROJECT_ROOT,
        env=run_env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    return json.loads(out.read_text())


def _overlap(runs: dict[str, Any]) -> bool:
    (a, b) = runs.values()
    return a["start"] < b["end"] and b["start"] < a["end"]


@pytest.mark.slow
def test_two_sites_on_postgres_and_on_sqlite_give_the_same_metrics(
    tmp_path: Path,
    pg_server: PgServer,  # noqa: F811
    mlflow_server: Any,  # noqa: F811
) -> None:
    db = "dagster_fleet"
    pg_server.create_database(db)
    pg = _fleet_demo(
        tmp_path / "pg",
        PROJECT_ROOT / "config" / "dagster-postgres.yaml",
        pg_server.env(db) | {"MLFLOW_TRACKING_URI": mlflow_server.url},
    )
    sites = sorted(pg["runs"])
    assert len(sites) == 2 and pg["success"]
    # the two partitions ran at the same time (the queue allows two runs), no lock error
    assert _overlap(pg["runs"])

    # Postgres holds the runs, the materialisations of every asset of both partitions ...
    runs = pg_server.query(db, "select run_id, status from runs where pipeline_name = 'fleet_job'")
    assert sorted(runs) == sorted((r["run_id"], "SUCCESS") for r in pg["runs"].values())
    mats = pg_server.query(
        db,
        "select partition, count(distinct asset_key) from event_logs "
        "where dagster_event_type = 'ASSET_MATERIALIZATION' group by partition order by 1",
    )
    assert [p for p, _ in mats if p] == sites
    assert all(n >= 12 for p, n in mats if p)  # ingest, SQL models, model, control, deploy
    summary = pg_server.query(
        db,
        "select count(*) from event_logs where dagster_event_type = 'ASSET_MATERIALIZATION' "
        "and asset_key = '[\"fleet_summary\"]'",
    )
    assert summary == [(1,)]
    # ... and MLflow's registry: a zone model and a controller version per site
    versions = dict(
        pg_server.query(
            "mlflow",
            "select name, count(*) from model_versions where name like 'fleet-%%' group by name",
        )
    )
    assert {f"{s}-{kind}" for s in sites for kind in ("pimodnn", "controller")} <= set(versions)

    sqlite = _fleet_demo(tmp_path / "sqlite", PROJECT_ROOT / "config" / "dagster.yaml", {})
    assert sqlite["success"] and _overlap(sqlite["runs"])
    assert (tmp_path / "sqlite" / "dagster_home" / "history" / "runs.db").exists()

    def metrics(result: dict[str, Any]) -> list[dict[str, Any]]:
        return [{k: row[k] for k in METRICS} for row in result["fleet_table"]]

    assert metrics(pg) == metrics(sqlite)  # same seeds, same numbers, whatever the storage
    assert all(row["mae_c"] is not None for row in metrics(pg))

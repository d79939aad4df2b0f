"""Real servers for tests: a throw-away PostgreSQL cluster, an `mlflow server` on it, and a
Dagster instance built from config/dagster-postgres.yaml. No mocks.

The servers themselves are `pipeline.services.postgres` (the fleet demo runs on the same
code, re-exported here); this module adds the Dagster instance and the pytest fixtures:

    server = start_pg_server()                     # initdb + pg_ctl start, a free port
    url = server.create_database("mlflow")         # postgresql+psycopg2://postgres@127.0.0.1:P/mlflow
    mlflow = start_mlflow_server(url, workdir)     # returns once /health answers
    instance = dagster_instance(home, server.env("dagster"))   # after create_database("dagster")
    ...
    instance.dispose(); mlflow.stop(); server.stop()

Pytest fixtures (import them into a test module: `from tests.pg_server import pg_server,
mlflow_server, pg_instance  # noqa: F401`, or list the module in the top conftest's
`pytest_plugins`):

    pg_server      session: one cluster for the whole run (skips when PostgreSQL is absent)
    mlflow_server  session: `mlflow server` on database `mlflow` (about 20 s to start on 2
                   cores, so once; tests keep their registered-model names apart)
    pg_databases   function: a fresh Dagster database for this test (`PgDatabases`)
    pg_instance    function: a DagsterInstance on it, THERMOPILOT_PG_* and DAGSTER_HOME set
                   (monkeypatched), so multiprocess and Celery step processes find it too

PostgreSQL comes from the machine: `initdb`, `pg_ctl` and `postgres` on PATH, or Debian's
/usr/lib/postgresql/<version>/bin (package `postgresql`, which .ci/run installs when absent).
As root (CI, the dev machines) the cluster runs as the `postgres` user (created by the
Debian package) or `nobody`: PostgreSQL refuses to run as root.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from pipeline.services.postgres import (  # noqa: F401 - re-exported for the tests
    DAGSTER_PG_CONFIG,
    PG_ENV_DEFAULTS,
    MlflowServer,
    PgServer,
    PgUnavailable,
    _run_as,
    find_pg_bin,
    free_port,
    start_mlflow_server,
    start_pg_server,
)


def dagster_instance(home: Path, env: dict[str, str] | None = None) -> Any:
    """A DagsterInstance from config/dagster-postgres.yaml (copied to `home`/dagster.yaml).

    `env` (e.g. `PgServer.env()`) is put into os.environ first: the file reads the server
    from THERMOPILOT_PG_*, and a multiprocess or Celery step process rebuilds the instance
    from the same variables. Use it as a context manager or call .dispose()."""
    from dagster import DagsterInstance

    for k, v in (env or {}).items():
        os.environ[k] = v
    home.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(DAGSTER_PG_CONFIG, home / "dagster.yaml")
    return DagsterInstance.from_config(str(home))


@dataclass
class PgDatabases:
    """A fresh Dagster database on the session's server, for one test."""

    server: PgServer
    dagster_db: str

    @property
    def dagster_url(self) -> str:
        return self.server.url(self.dagster_db)

    def env(self) -> dict[str, str]:
        return self.server.env(self.dagster_db)


def fresh_databases(server: PgServer, tag: str) -> PgDatabases:
    """Create (or recreate) database `dagster_<tag>`."""
    safe = "".join(c if c.isalnum() else "_" for c in tag.lower())[-40:]
    dbs = PgDatabases(server, f"dagster_{safe}")
    server.create_database(dbs.dagster_db)
    return dbs


# -- pytest fixtures ----------------------------------------------------------------------------
# Each test module that imports a session fixture gets its own copy of it from pytest; the
# servers are shared all the same: started once, stopped when the last copy finishes.
_shared: dict[str, Any] = {}
_users: dict[str, int] = {}


def _acquire(key: str, start: Any) -> Any:
    if key not in _shared:
        _shared[key] = start()
    _users[key] = _users.get(key, 0) + 1
    return _shared[key]


def _release(key: str) -> None:
    _users[key] -= 1
    if _users[key] == 0:
        _shared.pop(key).stop()


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PgServer]:
    try:
        find_pg_bin()
        _run_as()
    except PgUnavailable as e:
        pytest.skip(str(e))
    server = _acquire("pg", start_pg_server)
    try:
        yield server
    finally:
        _release("pg")


@pytest.fixture(scope="session")
def mlflow_server(
    pg_server: PgServer, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[MlflowServer]:
    def start() -> MlflowServer:
        url = pg_server.create_database("mlflow")
        return start_mlflow_server(url, tmp_path_factory.mktemp("mlflow-server"))

    server = _acquire("mlflow", start)
    try:
        yield server
    finally:
        _release("mlflow")


@pytest.fixture
def pg_databases(pg_server: PgServer, request: pytest.FixtureRequest) -> PgDatabases:
    return fresh_databases(pg_server, request.node.name)


@pytest.fixture
def pg_instance(
    pg_databases: PgDatabases, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> Iterator[Any]:
    home = tmp_path / "dagster_home"
    for k, v in pg_databases.env().items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("DAGSTER_HOME", str(home))
    instance = dagster_instance(home)
    try:
        yield instance
    finally:
        instance.dispose()

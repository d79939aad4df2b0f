# ruff: noqa: F811 - the fixtures of tests/pg_server.py are imported by name
"""Dagster and MLflow on a real PostgreSQL server started by the test (tests/pg_server.py).

A two-site partitioned job (tests/executor_jobs.py: one day of EnergyPlus per site, an
MLflow run and a registered version per site) runs on the multiprocess executor with
config/executors/multiprocess.yaml, through a DagsterInstance built from
config/dagster-postgres.yaml; the runs, the materialisations and the registry versions are
then read back from Postgres with psycopg2. The same sites on SQLite give the same values.
"""

from __future__ import annotations

import os

import dagster as dg
import pytest

from tests.executor_jobs import (
    PROBE_SITES,
    TAG_ENV,
    load_run_config,
    model_name,
    probe_multiprocess_job,
    probe_trends,
)
from tests.pg_server import (  # noqa: F401 - fixtures
    DAGSTER_PG_CONFIG,
    PgDatabases,
    PgServer,
    mlflow_server,
    pg_databases,
    pg_instance,
    pg_server,
)

MULTIPROCESS = DAGSTER_PG_CONFIG.parent / "executors" / "multiprocess.yaml"


def test_instance_from_the_config_file_is_postgres(
    pg_instance: dg.DagsterInstance, pg_databases: PgDatabases
) -> None:
    from dagster_postgres import (
        PostgresEventLogStorage,
        PostgresRunStorage,
        PostgresScheduleStorage,
    )

    assert isinstance(pg_instance.run_storage, PostgresRunStorage)
    assert isinstance(pg_instance.event_log_storage, PostgresEventLogStorage)
    assert isinstance(pg_instance.schedule_storage, PostgresScheduleStorage)
    tables = {
        r[0]
        for r in pg_databases.server.query(
            pg_databases.dagster_db,
            "select table_name from information_schema.tables where table_schema = 'public'",
        )
    }
    assert {"runs", "event_logs", "jobs", "instigators", "concurrency_limits"} <= tables


def test_two_site_job_on_postgres_multiprocess_and_mlflow_server(
    pg_instance: dg.DagsterInstance,
    pg_databases: PgDatabases,
    mlflow_server,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import mlflow

    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_server.url)
    monkeypatch.setenv(TAG_ENV, "pg")
    mlflow.set_tracking_uri(mlflow_server.url)
    mlflow.set_registry_uri(mlflow_server.url)
    run_config = load_run_config(MULTIPROCESS)
    run_ids = {}
    for site in PROBE_SITES:
        result = dg.execute_job(
            dg.reconstructable(probe_multiprocess_job),
            instance=pg_instance,
            run_config=run_config,
            tags={"dagster/partition": site},
        )
        assert result.success, site
        run_ids[site] = result.run_id

    server: PgServer = pg_databases.server
    db = pg_databases.dagster_db
    # runs: both succeeded, each tagged with its partition
    runs = dict(server.query(db, "select run_id, status from runs"))
    assert runs == {rid: "SUCCESS" for rid in run_ids.values()}
    tagged = server.query(db, "select run_id, value from run_tags where key = 'dagster/partition'")
    assert dict(tagged) == {rid: site for site, rid in run_ids.items()}
    # materialisations: two assets x two partitions, stored in the event log
    mats = server.query(
        db,
        "select asset_key, partition, run_id from event_logs "
        "where dagster_event_type = 'ASSET_MATERIALIZATION' order by asset_key, partition",
    )
    assert sorted((a, p) for a, p, _ in mats) == sorted(
        (f'["{key}"]', site) for key in ("probe_model", "probe_trends") for site in PROBE_SITES
    )
    assert {r for *_, r in mats} == set(run_ids.values())
    # the steps ran in their own processes (multiprocess executor), not in this one
    starts = server.query(
        db,
        "select count(distinct step_key) from event_logs where dagster_event_type = 'STEP_START'",
    )
    assert starts == [(2,)]
    for site in PROBE_SITES:
        record = pg_instance.fetch_materializations(
            dg.AssetRecordsFilter(asset_key=dg.AssetKey("probe_trends"), asset_partitions=[site]),
            limit=1,
        ).records[0]
        meta = record.asset_materialization.metadata  # type: ignore[union-attr]
        assert meta["pid"].value != os.getpid()
    # the warehouse pool was claimed through the Postgres concurrency tables
    pools = server.query(db, "select concurrency_key from concurrency_limits")
    assert ("warehouse",) in pools

    # MLflow: runs and the registry live in the server's Postgres database
    names = [model_name(s) for s in PROBE_SITES]
    models = server.query("mlflow", "select name from registered_models where name like 'pg-%%'")
    assert sorted(m for (m,) in models) == sorted(names)
    versions = server.query(
        "mlflow",
        "select name, version, run_id from model_versions where name like 'pg-%%' order by name",
    )
    assert [(n, v) for n, v, _ in versions] == [(n, 1) for n in sorted(names)]
    aliases = server.query(
        "mlflow",
        "select name, alias, version from registered_model_aliases where name like 'pg-%%'",
    )
    assert sorted(aliases) == sorted((n, "candidate", 1) for n in names)
    runs_ml = server.query(
        "mlflow",
        "select r.run_uuid, r.status, t.value from runs r join tags t on t.run_uuid = r.run_uuid "
        "where t.key = 'site'",
    )
    assert {site for *_, site in runs_ml} == set(PROBE_SITES)
    assert {status for _, status, _ in runs_ml} == {"FINISHED"}
    assert {rid for _, _, rid in versions} == {rid for rid, *_ in runs_ml}
    coil = dict(
        server.query(
            "mlflow",
            "select t.value, m.value from metrics m join tags t on t.run_uuid = m.run_uuid "
            "where t.key = 'site' and m.key = 'coil_energy_kwh'",
        )
    )
    # the same two sites on SQLite (an ephemeral instance, in process): the same values
    for site in PROBE_SITES:
        res = dg.materialize([probe_trends], partition_key=site)
        sqlite_kwh = res.output_for_node("probe_trends")["coil_energy_kwh"]
        assert coil[site] == pytest.approx(sqlite_kwh, abs=0)
    client = mlflow.MlflowClient()
    assert client.get_model_version_by_alias(names[0], "candidate").version == "1"

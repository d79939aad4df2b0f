# ruff: noqa: F811 - the fixtures of tests/pg_server.py are imported by name
"""Dagster's Celery executor for real: the test starts redis-server (Debian's package) on a
free port and a dagster-celery worker with config/executors/celery.yaml, then runs the
two-step probe job (tests/executor_jobs.py) for one site on the Postgres instance; its steps
run in the worker. Skipped when redis-server or PostgreSQL is not installed (.ci/run
installs both)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import dagster as dg
import pytest

from pipeline.paths import PROJECT_ROOT
from tests.executor_jobs import PROBE_SITES, TAG_ENV, load_run_config, probe_celery_job
from tests.pg_server import (  # noqa: F401 - fixtures
    PgDatabases,
    free_port,
    pg_databases,
    pg_instance,
    pg_server,
)
from tests.processes import stop_group

CELERY_YAML = PROJECT_ROOT / "config" / "executors" / "celery.yaml"
WORKER_READY_S = 90.0


@pytest.fixture
def redis_url(tmp_path: Path) -> Iterator[str]:
    exe = shutil.which("redis-server")
    if exe is None:
        pytest.skip("redis-server not installed (Debian package redis-server; .ci/run installs it)")
    import redis

    port = free_port()
    folder = tmp_path / "redis"
    folder.mkdir()
    cmd = [exe, "--port", str(port), "--bind", "127.0.0.1", "--dir", str(folder)]
    cmd += ["--save", "", "--appendonly", "no", "--protected-mode", "yes"]
    with (folder / "redis.log").open("wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        client = redis.Redis(host="127.0.0.1", port=port)
        deadline = time.monotonic() + 30
        while True:
            try:
                client.ping()
                break
            except redis.ConnectionError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(
                        "redis-server did not start:\n" + (folder / "redis.log").read_text()
                    ) from None
                time.sleep(0.2)
        yield f"redis://127.0.0.1:{port}"
    finally:
        stop_group(proc)


def _wait_for_worker(log: Path, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + WORKER_READY_S
    while time.monotonic() < deadline:
        text = log.read_text(errors="replace") if log.exists() else ""
        if " ready." in text:
            return
        if proc.poll() is not None:
            raise RuntimeError(f"the celery worker exited ({proc.returncode}):\n{text[-3000:]}")
        time.sleep(0.5)
    raise RuntimeError(
        f"the celery worker was not ready in {WORKER_READY_S:.0f} s:\n{text[-3000:]}"
    )


def test_two_step_job_runs_on_a_celery_worker(
    pg_instance: dg.DagsterInstance,
    pg_databases: PgDatabases,
    redis_url: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("THERMOPILOT_CELERY_BROKER", f"{redis_url}/0")
    monkeypatch.setenv("THERMOPILOT_CELERY_BACKEND", f"{redis_url}/1")
    monkeypatch.setenv(TAG_ENV, "celery")
    env = os.environ.copy()
    bin_dir = str(Path(sys.executable).parent)
    env["PATH"] = bin_dir + os.pathsep + env.get("PATH", "")  # `celery` of this venv
    env["PYTHONPATH"] = str(PROJECT_ROOT)  # the worker imports tests.executor_jobs
    log = tmp_path / "celery-worker.log"
    cmd = [
        str(Path(bin_dir) / "dagster-celery"),
        "worker",
        "start",
        "-A",
        "dagster_celery.app",
        "-y",
        str(CELERY_YAML),
        "-n",
        "thermopilot-test",
        "--",
        "--concurrency",
        "1",
        "--pool",
        "solo",
        "--logfile",
        str(log),
    ]
    t0 = time.perf_counter()
    with (tmp_path / "celery-start.log").open("wb") as out:
        worker = subprocess.Popen(
            cmd,
            cwd=PROJECT_ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        _wait_for_worker(log, worker)
        ready_s = time.perf_counter() - t0
        site = PROBE_SITES[0]
        result = dg.execute_job(
            dg.reconstructable(probe_celery_job),
            instance=pg_instance,
            run_config=load_run_config(CELERY_YAML),
            tags={"dagster/partition": site},
        )
        assert result.success
    finally:
        stop_group(worker)
    run_s = time.perf_counter() - t0 - ready_s
    server, db = pg_databases.server, pg_databases.dagster_db
    assert server.query(db, "select status from runs") == [("SUCCESS",)]
    steps = server.query(
        db,
        "select step_key from event_logs where dagster_event_type = 'STEP_SUCCESS' order by id",
    )
    assert steps == [("probe_trends",), ("probe_model",)]
    record = pg_instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=dg.AssetKey("probe_trends"), asset_partitions=[site]),
        limit=1,
    ).records[0]
    meta = record.asset_materialization.metadata  # type: ignore[union-attr]
    assert meta["pid"].value != os.getpid()  # the step ran in the worker
    text = log.read_text(errors="replace")
    assert "execute_plan" in text and "succeeded" in text
    print(f"celery worker ready in {ready_s:.1f} s, job ran in {run_s:.1f} s")

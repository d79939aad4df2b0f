"""Dagster's own machinery from a command: `dagster-daemon run` for the project's workspace,
runs queued with `dagster job launch`, and what the instance says of them afterwards (status,
times, failed steps). The fleet demo and the drift story use it."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipeline import paths

TERMINAL = {"SUCCESS", "FAILURE", "CANCELED"}


def start_daemon(env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    """`dagster-daemon run` for the project's workspace (run queue, sensors, schedules); its
    output is appended to `log`."""
    exe = Path(sys.executable).with_name("dagster-daemon")
    with open(log, "ab") as out:
        return subprocess.Popen(
            [str(exe), "run", "-w", str(paths.PROJECT_ROOT / "workspace.yaml")],
            cwd=paths.PROJECT_ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )


def stop_daemon(proc: subprocess.Popen[bytes], timeout_s: float = 60) -> None:
    """SIGTERM, as a service manager stops it; SIGKILL if it has not gone in `timeout_s`."""
    proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@contextlib.contextmanager
def daemon(env: dict[str, str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """The daemon for the length of a `with` block."""
    proc = start_daemon(env, log)
    try:
        yield proc
    finally:
        stop_daemon(proc)


def dagster_cli(args: list[str], env: dict[str, str]) -> str:
    """One `dagster ...` command on the project's workspace (e.g. `sensor start NAME`); its
    output, or a RuntimeError with its stderr."""
    cmd = [str(Path(sys.executable).with_name("dagster")), *args]
    cmd += ["-w", str(paths.PROJECT_ROOT / "workspace.yaml")]
    done = subprocess.run(cmd, cwd=paths.PROJECT_ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"dagster {' '.join(args)} failed:\n{done.stderr[-3000:]}")
    return done.stdout


def launch(
    job: str,
    site: str | None,
    run_config: dict[str, Any],
    env: dict[str, str],
    tags: dict[str, str] | None = None,
) -> str:
    """Queue one run of `job` (for partition `site`) on the instance; return its run id."""
    run_id = str(uuid.uuid4())
    tags = ({"dagster/partition": site, "thermopilot/site": site} if site else {}) | (tags or {})
    args = ["job", "launch", "-j", job, "--run-id", run_id, "--config-json", json.dumps(run_config)]
    dagster_cli([*args, "--tags", json.dumps(tags)], env)
    return run_id


def cancel_unfinished(instance: Any, runs: dict[str, str]) -> None:
    """Stop the runs a command queued that have not finished (it was interrupted)."""
    for name, rid in runs.items():
        run = instance.get_run_by_id(rid)
        if run is None or run.status.value in TERMINAL:
            continue
        if run.status.value in {"QUEUED", "NOT_STARTED"}:
            instance.report_run_canceled(run, message="the command that queued it was interrupted")
        else:
            instance.run_launcher.terminate(rid)
        print(f"  cancelled {name} ({rid})", file=sys.stderr)


def wait(instance: Any, runs: dict[str, str], timeout_s: float, every_s: float = 20.0) -> None:
    """Until every run is finished; a line of statuses every `every_s` seconds."""
    t0 = last = time.monotonic()
    while True:
        status = {name: instance.get_run_by_id(rid).status.value for name, rid in runs.items()}
        if all(s in TERMINAL for s in status.values()):
            return
        if time.monotonic() - t0 > timeout_s:
            raise RuntimeError(f"runs not finished after {timeout_s / 60:.0f} min: {status}")
        if time.monotonic() - last >= every_s:
            last = time.monotonic()
            line = ", ".join(f"{k} {v}" for k, v in status.items())
            print(f"  [{time.monotonic() - t0:5.0f} s] {line}", flush=True)
        time.sleep(2.0)


def failures(instance: Any, run_id: str) -> dict[str, str]:
    """Failed step -> the first line of its error."""
    out = {}
    for record in instance.all_logs(run_id):
        event = record.dagster_event
        if event is not None and event.is_step_failure:
            error = event.event_specific_data.error
            out[str(event.step_key)] = (error.message if error else "").strip().splitlines()[0]
    return out


def run_times(instance: Any, run_id: str) -> dict[str, Any]:
    """Status, times and outcome of a run. `outcome` GATED: every failure is a blocking
    check (a gate the site's models did not pass), not an error."""
    rec = instance.get_run_record_by_id(run_id)
    start, end = rec.start_time, rec.end_time
    status = rec.dagster_run.status.value
    failed = failures(instance, run_id) if status == "FAILURE" else {}
    gated = bool(failed) and all("blocking asset check failed" in m for m in failed.values())
    return {
        "run_id": run_id,
        "status": status,
        "outcome": "GATED" if gated else status,
        "failed_steps": failed,
        "start": start,
        "end": end,
        "seconds": round(end - start, 1) if start and end else None,
    }

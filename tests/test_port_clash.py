"""Servers that did not start (issue 22, family 8): a listener on the fleet demo's fixed ports
stops `thermopilot fleet demo` at once with one line naming the port and who holds it; the
mlflow server the project starts is checked to be the process that answers on its port."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.services import ports
from pipeline.services.postgres import free_port


def _listen() -> tuple[socket.socket, int]:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s, s.getsockname()[1]


@pytest.mark.parametrize("which", ["THERMOPILOT_PG_PORT", "THERMOPILOT_MLFLOW_PORT"])
def test_a_held_port_stops_the_fleet_demo_at_once_in_one_line(tmp_path: Path, which: str) -> None:
    sock, port = _listen()
    env = os.environ | {
        "THERMOPILOT_PG_PORT": str(free_port()),
        "THERMOPILOT_MLFLOW_PORT": str(free_port()),
        which: str(port),
        "THERMOPILOT_STATE": str(tmp_path / "state"),
    }
    exe = Path(sys.executable).with_name("thermopilot")
    t0 = time.monotonic()
    with sock:
        done = subprocess.run(
            [str(exe), "fleet", "demo", "--backend", "postgres", "--sites", "1", "--profile", "smoke"],
            capture_output=True, text=True, timeout=60, env=env,
        )  # fmt: skip
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1, done.stderr
    assert f"port {port}" in err[0] and f"pid {os.getpid()}" in err[0] and which in err[0]
    assert time.monotonic() - t0 < 30


def test_the_holder_of_a_port_is_named() -> None:
    sock, port = _listen()
    with sock:
        assert not ports.is_free(port) and ports.listeners(port) == {os.getpid()}
        with pytest.raises(
            ports.PortInUse, match=rf"port {port} \(x\) is in use by pid {os.getpid()}"
        ):
            ports.require_free(port, "x", "X_PORT")
        assert not ports.owned_by(port, os.getpgid(os.getpid()) + 10**6)
    assert ports.is_free(port)


def test_make_ui_port_check_is_one_line() -> None:
    sock, port = _listen()
    with sock:
        done = subprocess.run(
            [sys.executable, "-m", "pipeline.services.ports", f"{port}:MLflow UI"],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert f"port {port} (MLflow UI) is in use by pid {os.getpid()}" in done.stderr

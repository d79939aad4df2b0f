"""The bench of the BACnet tests: a virtual BMS (`thermopilot site serve-bacnet`) and
`thermopilot serve` as real processes on loopback, each on a port nobody holds, every wait
bounded in time."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from pipeline.bms.client import BacnetClient
from pipeline.paths import PROJECT_ROOT
from pipeline.services.ports import free_udp_port
from tests.processes import stop_group

SITE_FILE = PROJECT_ROOT / "sites" / "virtual_office.toml"
CLI = [str(Path(sys.executable).with_name("thermopilot"))]


def site_file(folder: Path, port: int, **bacnet: object) -> Path:
    """The virtual office's site file with its device on `port` and `bacnet` keys set."""
    text = SITE_FILE.read_text(encoding="utf-8").replace("127.0.0.1:47808", f"127.0.0.1:{port}")
    extra = "".join(f"{k} = {json.dumps(v)}\n" for k, v in bacnet.items())
    text = text.replace("[bacnet]\n", "[bacnet]\n" + extra, 1)
    path = folder / "site.toml"
    path.write_text(text, encoding="utf-8")
    return path


@dataclass
class Bms:
    proc: subprocess.Popen[bytes]
    out: Path
    log: Path
    port: int

    def wait(self, timeout_s: float = 300.0) -> dict:
        self.proc.wait(timeout=timeout_s)
        return json.loads((self.out / "summary.json").read_text())

    def stop(self) -> dict:
        stop_group(self.proc)
        return json.loads((self.out / "summary.json").read_text())

    def truth(self) -> pd.DataFrame:
        """The device's 15-minute ground truth, with the local times the report needs."""
        truth = pd.read_parquet(self.out / "truth.parquet")
        local = truth["ts_utc"].dt.tz_convert("America/New_York")
        return truth.assign(local_time=list(local))

    def writes(self) -> pd.DataFrame:
        return pd.read_parquet(self.out / "writes.parquet")


def env(state: Path) -> dict[str, str]:
    return {**os.environ, "THERMOPILOT_STATE": str(state), "PYTHONUNBUFFERED": "1"}


def start_bms(
    folder: Path, site: Path, port: int, step_s: float, *flags: str, days: int = 1
) -> Bms:
    out, log = folder / "bms", folder / "bms.log"
    cmd = [*CLI, "site", "serve-bacnet", "--site", str(site), "--days", str(days)]
    cmd += ["--speed", f"{900 / step_s:g}", "--out", str(out), *flags]
    proc = subprocess.Popen(
        cmd,
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
        env=env(folder / "state"),
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        text = log.read_text(errors="replace") if log.exists() else ""
        if "answers on" in text:
            return Bms(proc, out, log, port)
        if proc.poll() is not None:
            raise AssertionError(f"the virtual BMS exited {proc.returncode}:\n{text}")
        time.sleep(0.1)
    stop_group(proc)
    raise AssertionError("the virtual BMS did not answer in 120 s")


def serve_cmd(bundle: Path, site: Path, *flags: str) -> list[str]:
    return [*CLI, "serve", "--bundle", str(bundle), "--site", str(site), *flags]


def start_serve(folder: Path, bundle: Path, site: Path, *flags: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        serve_cmd(bundle, site, *flags),
        stdout=(folder / "serve.log").open("ab"),
        stderr=subprocess.STDOUT,
        env=env(folder / "state"),
        start_new_session=True,
    )


def run_serve(
    folder: Path, bundle: Path, site: Path, *flags: str, timeout_s: float = 240.0
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        serve_cmd(bundle, site, *flags),
        capture_output=True,
        text=True,
        env=env(folder / "state"),
        timeout=timeout_s,
    )


def decisions(folder: Path) -> pd.DataFrame:
    import duckdb

    path = folder / "state" / "serve" / "virtual-office" / "decisions.duckdb"
    with duckdb.connect(str(path), read_only=True) as con:
        return con.execute("SELECT * FROM decisions ORDER BY seq").df()


def wait_for(predicate, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"{what}: not within {timeout_s:g} s")


def steps_logged(folder: Path) -> int:
    status = folder / "state" / "serve" / "virtual-office" / "status.json"
    if not status.exists():
        return 0
    try:
        return int(json.loads(status.read_text())["steps"])
    except (ValueError, KeyError):
        return 0


def on_wire(port: int, fn):  # type: ignore[no-untyped-def]
    """`await fn(client, device address)` with a BACnet client of its own on loopback."""

    async def go():  # type: ignore[no-untyped-def]
        client = BacnetClient(f"127.0.0.1:{free_udp_port()}", timeout_s=2.0)
        await client.start()
        try:
            return await fn(client, f"127.0.0.1:{port}")
        finally:
            client.close()

    return asyncio.run(go())

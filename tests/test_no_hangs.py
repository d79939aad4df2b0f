"""No hangs (issue 22, family 2): every command that reads a file, given /dev/zero, a FIFO
nobody writes to, or a process substitution of random bytes, ends within 10 s with exit 0 or
2 and, at 2, one line. Run as separate processes through bash (a real <(...))."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.paths import PROJECT_ROOT
from tests.trend_files import wide_frame, wide_site, write_wide

SITE = str(PROJECT_ROOT / "sites" / "virtual_office.toml")
DAYS = "--train-days 1 --val-days 1 --test-days 1"
COMMANDS = {
    "ingest FILE": "ingest --site {site} {x}",
    "ingest --site": "ingest --site {x} {csv}",
    "fit --data": f"fit --site {{site}} --data {{x}} {DAYS}",
    "fit --site": f"fit --site {{x}} --data {{csv}} {DAYS}",
    "study --data": "study --site {site} --data {x} --train-days 1 --val-days 1 --test-days 1 --seeds 1",
    "act --obs": "act --bundle {tmp} --obs @{x}",
    "act --bundle": 'act --bundle {x} --obs "{{}}"',
    "site simulate --weather": "site simulate --weather {x} --days 1 --out {tmp}/out",
}
INPUTS = {
    "dev_zero": "/dev/zero",
    "fifo": "{tmp}/fifo",
    "process_substitution": "<(head -c 200000 /dev/urandom)",
}


@pytest.mark.slow
@pytest.mark.parametrize("inp", sorted(INPUTS))
@pytest.mark.parametrize("cmd", sorted(COMMANDS))
def test_every_file_argument_ends_within_10_s(tmp_path: Path, cmd: str, inp: str) -> None:
    os.mkfifo(tmp_path / "fifo")
    site = str(wide_site(tmp_path)) if cmd.startswith("ingest FILE") else SITE
    csv = str(write_wide(tmp_path, wide_frame(periods=4)))
    x = INPUTS[inp].format(tmp=tmp_path)
    line = COMMANDS[cmd].format(site=site, x=x, csv=csv, tmp=tmp_path)
    exe = Path(sys.executable).with_name("thermopilot")
    env = os.environ | {"THERMOPILOT_STATE": str(tmp_path / "state")}
    t0 = time.monotonic()
    done = subprocess.run(
        ["bash", "-c", f"{exe} {line}"], capture_output=True, text=True, timeout=30, env=env
    )
    took = time.monotonic() - t0
    err = done.stderr.strip().splitlines()
    assert took < 10, f"{line}: {took:.1f} s"
    assert done.returncode in (0, 2), done.stderr[-2000:]
    if done.returncode == 2:
        assert len(err) == 1 and err[0].startswith("thermopilot "), done.stderr

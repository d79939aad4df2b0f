"""`thermopilot act --bundle PATH --obs JSON`: one decision of a controller bundle, as JSON.

`--obs` is a JSON object (or @FILE): the site-file roles zone_temp, outdoor_temp, solar,
occupancy in the site's units, and timestamp (ISO 8601; naive = the site's wall clock)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    p = sub.add_parser("act", help="one decision of a controller bundle (JSON in, JSON out)")
    p.add_argument("--bundle", required=True, type=Path, help="bundle folder")
    p.add_argument("--obs", required=True, help="observation JSON, or @FILE")
    p.add_argument("--now", help="the current time (ISO 8601; default: the clock)")
    p.set_defaults(func=run)


OBS_LIMIT = 1 << 20  # an observation is a few hundred bytes
OBS_WAIT_S = 10.0  # how long a pipe (`--obs @<(...)`) may take to send it


def _read_obs(path: Path) -> str:
    """`--obs @FILE`: a regular file or a pipe, at most OBS_LIMIT bytes, never a hang."""
    import os
    import select
    import stat

    from pipeline.cli import UsageError

    try:
        mode = path.stat().st_mode
    except OSError as e:
        raise UsageError(f"--obs: {path}: cannot be read ({e.strerror})") from e
    if stat.S_ISREG(mode):
        with path.open("rb") as f:
            data = f.read(OBS_LIMIT + 1)
    elif stat.S_ISFIFO(mode):
        fd, chunks, data = os.open(path, os.O_RDONLY | os.O_NONBLOCK), [], b""
        try:
            while len(data) <= OBS_LIMIT:
                try:
                    chunk = os.read(fd, 65536)
                except BlockingIOError:
                    if not select.select([fd], [], [], OBS_WAIT_S)[0]:
                        raise UsageError(
                            f"--obs: {path}: nothing came in {OBS_WAIT_S:g} s"
                        ) from None
                    continue
                if not chunk:
                    break
                chunks.append(chunk)
                data = b"".join(chunks)
        finally:
            os.close(fd)
    else:
        raise UsageError(f"--obs: {path}: not a file or a pipe")
    if len(data) > OBS_LIMIT:
        raise UsageError(f"--obs: {path}: more than {OBS_LIMIT} bytes (an observation is small)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise UsageError(f"--obs: {path}: not UTF-8 text") from e


def run(args: argparse.Namespace) -> int:
    import datetime as dt

    from pipeline.cli import UsageError
    from pipeline.deploy.runtime import BundleError, load_controller

    text = _read_obs(Path(args.obs[1:])) if args.obs.startswith("@") else args.obs
    try:
        obs = json.loads(text)
    except json.JSONDecodeError as e:
        raise UsageError(f"--obs: not JSON ({e.msg} at line {e.lineno} column {e.colno})") from e
    try:
        now = dt.datetime.fromisoformat(args.now) if args.now else None
    except ValueError as e:
        raise UsageError(f"--now: expected an ISO 8601 time, got {args.now!r}") from e
    if not args.bundle.is_dir():
        raise UsageError(f"{args.bundle}: not a bundle folder")
    try:
        controller = load_controller(args.bundle)
    except BundleError as e:
        raise UsageError(str(e)) from e
    print(json.dumps(controller.act(obs, now=now), indent=1))
    return 0

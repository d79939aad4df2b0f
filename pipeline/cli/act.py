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


def run(args: argparse.Namespace) -> int:
    import datetime as dt

    from pipeline.cli import UsageError
    from pipeline.deploy.runtime import BundleError, load_controller

    text = Path(args.obs[1:]).read_text() if args.obs.startswith("@") else args.obs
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

"""Output paths checked before the work starts, and JSON written atomically.

A `--json`, `--save`, `--report` or `--out` that points at a directory, at a place that cannot
be written, or (for a folder) at an existing file used to end in a traceback after the work was
done, and a fitted model was lost. `check` runs on the parsed arguments of every command before
the command itself; `write_json` writes to a temporary name beside the target, then renames.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path
from typing import Any

# argument dest -> "file" or "dir"; (command, dest) wins over dest alone
KINDS: dict[str | tuple[str, str], str] = {
    "json": "file",
    "save": "dir",
    "report": "dir",
    "truth": "file",
    "cache": "dir",
    ("ingest", "out"): "file",
    ("site", "out"): "dir",
}


def check(args: argparse.Namespace) -> None:
    """UsageError naming the flag for the first output path that cannot be written."""
    from pipeline.cli import UsageError

    for dest, value in vars(args).items():
        kind = KINDS.get((args.command, dest)) or KINDS.get(dest)
        if kind is None or not isinstance(value, Path):
            continue
        flag = f"--{dest.replace('_', '-')}"
        why = _problem(value, kind)
        if why:
            raise UsageError(f"{flag} {value}: {why}")


def _problem(path: Path, kind: str) -> str | None:
    if kind == "file" and path.is_dir():
        return "is a directory (expected a file path)"
    if kind == "dir" and path.exists() and not path.is_dir():
        return "is a file (expected a folder)"
    parent = path.parent if kind == "file" or not path.exists() else path
    while not parent.exists():  # the folders that would be made
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is not a folder"
    try:  # the real test (os.access says yes to root everywhere)
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        return f"cannot write in {parent} ({e.strerror})"
    return None


def write_json(path: Path, value: Any) -> None:
    """`value` as indented JSON at `path`, atomically (never half a file under its name)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(value, f, indent=2, default=str)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise

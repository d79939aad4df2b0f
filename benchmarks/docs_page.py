"""Each benchmark writes its latest figures to `docs/benchmarks/<name>.md`, with the date, the
machine and the command line, so the documentation's numbers come from a run and not from
someone's typing (the Benchmarks page of the docs includes every such page)."""

from __future__ import annotations

import datetime as dt
import os
import platform
import sys
from pathlib import Path
from typing import Any

PAGES = Path(__file__).resolve().parents[1] / "docs" / "benchmarks"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"load average {load:.2f} at the end"
    )


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _rows(prefix: str, value: Any) -> list[tuple[str, str]]:
    if isinstance(value, dict):
        out: list[tuple[str, str]] = []
        for k, v in value.items():
            out += _rows(f"{prefix}.{k}" if prefix else str(k), v)
        return out
    return [(prefix, _cell(value))]


def write(name: str, title: str, results: dict[str, Any], notes: str = "") -> Path:
    """Write `docs/benchmarks/<name>.md`: a key/value table of `results` (nested keys
    dotted) under the date, machine and command."""
    PAGES.mkdir(parents=True, exist_ok=True)
    command = " ".join([Path(sys.argv[0]).as_posix().split("/")[-1], *sys.argv[1:]])
    lines = [
        f"### {title}",
        "",
        f"`benchmarks/{command}` on {dt.date.today().isoformat()}; {machine()}.",
        "",
        *([notes, ""] if notes else []),
        "| measure | value |",
        "| --- | --- |",
        *[f"| `{k}` | {v} |" for k, v in _rows("", results)],
        "",
    ]
    path = PAGES / f"{name}.md"
    path.write_text("\n".join(lines))
    print(f"docs page: {path}")
    return path


def write_markdown(name: str, title: str, body: str) -> Path:
    """Write `docs/benchmarks/<name>.md`: the benchmark's own Markdown (a table it printed)
    under the date, machine and command."""
    PAGES.mkdir(parents=True, exist_ok=True)
    command = " ".join([Path(sys.argv[0]).as_posix().split("/")[-1], *sys.argv[1:]])
    head = f"### {title}\n\n`benchmarks/{command}` on {dt.date.today().isoformat()}; {machine()}.\n"
    path = PAGES / f"{name}.md"
    path.write_text(f"{head}\n{body}\n")
    print(f"docs page: {path}")
    return path

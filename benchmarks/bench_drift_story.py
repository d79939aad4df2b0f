"""The drift story twice, on a Dagster instance with its daemon: with the undeclared change and
a restart of the daemon in the middle, and without a change (the false-alarm check).

    .venv/bin/python benchmarks/bench_drift_story.py [--restart-after 5] [--days-after 23]
        [--json PATH]

Each is `thermopilot story drift` in its own state folder (state/story/drift,
state/story/drift-no-change), run one after the other (the machine has two cores). Their pages
are docs/drift-story.md and docs/drift-story-no-change.md, with their plots; this prints both
verdicts side by side and writes docs/benchmarks/bench_drift_story.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import docs_page

ROOT = Path(__file__).resolve().parents[1]
THERMOPILOT = ROOT / ".venv" / "bin" / "thermopilot"
DOCS = ROOT / "docs"


def _story(name: str, extra: list[str], days_after: int) -> dict[str, Any]:
    out = ROOT / "state" / "story" / f"{name}.json"
    cmd = [str(THERMOPILOT), "story", "drift", "--days-after", str(days_after), *extra]
    cmd += ["--json", str(out), "--page", str(DOCS / f"{name}.md")]
    print(f"$ {' '.join(cmd[1:])}", flush=True)
    rc = subprocess.run(cmd, cwd=ROOT).returncode  # its timeline streams to this terminal
    if not out.exists():
        sys.exit(f"{name}: the story wrote no JSON (exit {rc})")
    return json.loads(out.read_text()) | {"exit_code": rc}


def _figures(r: dict[str, Any]) -> dict[str, Any]:
    return {
        "all promises held": all(v["held"] for v in r["verdicts"]),
        "wall minutes": round(r["wall_seconds"] / 60, 1),
        "retrain runs (sensor)": r["retrain_runs"],
        "retrain requested after [s]": r["retrain_requested_after_s"],
        "boundary (streak rule)": r["boundary"],
        "boundary error [days]": r["boundary_error_days"],
        "change point (ruptures)": r["changepoint"],
        "old / new model MAE on the new regime's test days [°C]": (
            f"{r['old_mae_c']} / {r['new_mae_c']}" if r["new_mae_c"] is not None else None
        ),
        "new / old MAE": round(r["mae_ratio"], 3) if r["mae_ratio"] is not None else None,
        "batches": len(r["ingest_runs_per_batch"]),
        "batches ingested other than once": sum(
            1 for n in r["ingest_runs_per_batch"].values() if n != 1
        ),
        "runs": len(r["runs"]),
        "daemon restart": r["restart"]["after"] if r["restart"] else None,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--restart-after", type=int, default=5)
    p.add_argument("--days-after", type=int, default=23)
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    change = _story("drift-story", ["--restart-after", str(args.restart_after)], args.days_after)
    quiet = _story("drift-story-no-change", ["--no-change"], args.days_after)
    rows = {"change + restart": _figures(change), "no change": _figures(quiet)}
    keys = list(rows["change + restart"])
    table = [
        "| measure | change, daemon restarted | no change |",
        "| --- | --- | --- |",
        *(f"| {k} | {rows['change + restart'][k]} | {rows['no change'][k]} |" for k in keys),
    ]
    body = "\n".join(table)
    print("\n" + body)
    docs_page.write_markdown(
        "bench_drift_story",
        "The drift story, with a change and a daemon restart, and without a change",
        body + "\n\nTimelines: [with the change](../drift-story.md), "
        "[without](../drift-story-no-change.md).",
    )
    if args.json:
        args.json.write_text(json.dumps({"change": change, "no_change": quiet}, indent=2))
    return 0 if all(r["all promises held"] for r in rows.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

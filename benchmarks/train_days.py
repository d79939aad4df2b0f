"""The demo state's train and validation days as a closed-loop plan: where a benchmark chooses
a setting (never on the test days). Shared by choose_rules.py and choose_comfort_guard.py."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import docs_page

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline import paths  # noqa: E402
from pipeline.control.closed_loop import EvaluationPlan, first_local_midnight, first_test_day  # noqa: E402
from pipeline.control.evaluation import fleet_plan, plan_for  # noqa: E402
from pipeline.defs.io_manager import decode  # noqa: E402
from pipeline.defs.virtual_site import fleet_spec  # noqa: E402
from pipeline.site.config import SiteConfig  # noqa: E402


def handoff(asset: str, site: str) -> object:
    """An asset's stored value in the state (THERMOPILOT_STATE), as the pipeline handed it on."""
    return decode(json.loads((paths.state_dir() / "assets" / asset / f"{site}.json").read_text()))


def saving(agent: float, base: float) -> float:
    return round(1.0 - agent / base, 4)


def publish(
    args: argparse.Namespace,
    out: dict[str, Any],
    page: str,
    title: str,
    results: dict[str, Any],
    lines: list[str],
) -> None:
    """The chooser's JSON (`--json`) and, unless `--no-page`, its docs page with the table."""
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    if not args.no_page:
        docs_page.write(page, title, results, notes="\n".join(lines))


def train_validation_plan(site: SiteConfig, site_file: str) -> EvaluationPlan:
    """Every local day from the train span's first midnight to the test span's, not included;
    a fleet building runs with its own climate, geometry and gains, as its evaluation does."""
    name = site.site.name
    rw = handoff("regime_windows", name)
    tz = site.site.timezone
    start = first_local_midnight(rw.spans.train.start_ts, tz)  # type: ignore[attr-defined]
    stop = first_test_day(rw.spans, tz)  # type: ignore[attr-defined]
    plan = replace(plan_for(rw, site, 1, "dulles"), start=start, days=(stop - start).days)
    return fleet_plan(plan, fleet_spec(Path(site_file).resolve(), name))

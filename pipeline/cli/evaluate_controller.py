"""`thermopilot evaluate-controller [--days N] [--seed S] [--json PATH]`: the state's agent (or
one built for the seed) against the Guideline-36 baseline in closed loop on the virtual site."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pipeline.cli import seed, whole_days
from pipeline.cli.outputs import write_json
from pipeline.cli.train_agent import agent_config


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "evaluate-controller",
        help="closed-loop evaluation of the agent against the baseline on held-out days",
    )
    p.add_argument("--days", type=whole_days, default=14, help="held-out days (default 14)")
    p.add_argument("--seed", type=seed, default=0, help="the agent's seed")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the evaluation JSON here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import UsageError
    from pipeline.cli.state_runs import RunFailed, materialize

    if args.days < 1:
        raise UsageError(f"--days must be >= 1, got {args.days}")
    run_config = agent_config(args) | {"controller_evaluation": {"config": {"days": args.days}}}
    try:
        out = materialize("controller_evaluation", run_config)
    except RunFailed as e:
        print(f"thermopilot evaluate-controller: {e}", file=sys.stderr)
        return 1
    ev = out["values"]["controller_evaluation"]
    wanted = ("agent_keeps_comfort", "agent_saves_electricity")
    ev = {**ev, "checks": {k: v for k, v in out["checks"].items() if k in wanted}}
    print(
        f"{ev['days']} days from {ev['dates'][0]}: electricity {ev['agent_electric_kwh']:.1f} kWh "
        f"vs {ev['baseline_electric_kwh']:.1f} for G36 with its economizer (saving "
        f"{ev['saving_fraction']:.1%}; rules alone {ev['prior_rules_saving_fraction']:.1%}; "
        f"cost {ev['cost_saving_fraction']:.1%}, coil {ev['coil_saving_fraction']:.1%}), "
        f"violation {ev['agent_violation_ch_per_day']:.3f} vs "
        f"{ev['baseline_violation_ch_per_day']:.3f} degC*h/day"
    )
    if args.json:
        write_json(args.json, ev)
    return 0

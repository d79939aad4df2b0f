"""`thermopilot train-agent [--timesteps N] [--seed S] [--json PATH]`: the SAC agent of the state
(the demo's virtual site unless THERMOPILOT_SITE names another), building what is missing."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pipeline.cli import seed
from pipeline.cli.outputs import write_json


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "train-agent",
        help="train the SAC agent inside the learned model (builds missing upstream assets)",
    )
    p.add_argument("--timesteps", type=int, help="transitions to train on (default: SacConfig)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--json", type=Path, metavar="PATH", help="write the agent's summary here")
    p.set_defaults(func=run)


def agent_config(args: argparse.Namespace) -> dict[str, Any]:
    cfg: dict[str, Any] = {"seed": args.seed}
    if getattr(args, "timesteps", None) is not None:
        if args.timesteps < 1:
            from pipeline.cli import UsageError

            raise UsageError(f"--timesteps must be >= 1, got {args.timesteps}")
        cfg["timesteps"] = args.timesteps
    return {"sac_agent": {"config": cfg}}


def run(args: argparse.Namespace) -> int:
    from pipeline.cli.state_runs import RunFailed, materialize

    try:
        out = materialize("sac_agent", agent_config(args))
    except RunFailed as e:
        print(f"thermopilot train-agent: {e}", file=sys.stderr)
        return 1
    ref = out["values"]["sac_agent"].to_dict()
    summary = {k: ref[k] for k in ("path", "key", "train_seconds", "cached", "mlflow_run_id")}
    summary |= {"config": ref["config"], "term_scales": ref["term_scales"], "curve": ref["curve"]}
    how = "cached" if ref["cached"] else f"trained in {ref['train_seconds']} s"
    print(f"agent: {ref['path']} ({how})")
    if args.json:
        write_json(args.json, summary)
    return 0

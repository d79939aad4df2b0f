"""`thermopilot registry promote|rollback --model NAME [--version V]`: the operator's hands on the
MLflow registry aliases. `promote` re-checks the version's recorded gate; `rollback` returns
`production` to the version before (or to --version)."""

from __future__ import annotations

import argparse
import json
from typing import Any


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "registry", help="promote or roll back a registered model's production alias"
    )
    p.add_argument("action", choices=("promote", "rollback", "show"))
    p.add_argument(
        "--model", required=True, help="registered model, e.g. virtual-office-controller"
    )
    p.add_argument("--version", help="default: the candidate (promote) or the previous production")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import UsageError
    from pipeline.deploy import registry
    from pipeline.tracking import configure_mlflow

    mlflow = configure_mlflow()
    try:
        if args.action == "promote":
            out = registry.promote(mlflow, args.model, args.version)
        elif args.action == "rollback":
            out = registry.rollback(mlflow, args.model, args.version)
        else:
            out = {"model": args.model, **registry.aliases(mlflow, args.model)}
    except registry.RegistryError as e:
        raise UsageError(str(e)) from e
    print(json.dumps(out))
    return 0

"""`thermopilot` command line: one module per command, each adding its own subparser.

Exit codes: 0 success, 2 bad input (one-line error on stderr), 1 an unexpected failure.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# Commands in the order `--help` lists them; each module has add_parser(subparsers).
COMMANDS = ("ingest", "site", "fit", "study")


class UsageError(Exception):
    """Bad input the user can fix; printed as one line, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="thermopilot",
        description="BMS trend logs -> clean data -> physics-informed zone model -> controller",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"pipeline.cli.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"pipeline.cli.{name}":
                raise
            continue  # command not part of this build yet
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UsageError as e:
        print(f"thermopilot {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

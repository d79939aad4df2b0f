"""`thermopilot` command line: one module per command, each adding its own subparser.

One voice for every command:
- exit 0 on success;
- exit 2 for bad input (a bad argument, an unreadable file, a bad site file): one line on
  stderr, `thermopilot COMMAND: error: ...`, naming the file or the argument. Argparse's own
  errors take the same one-line form;
- anything else is a bug, not bad input: the traceback is printed and the exit code is 1.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Sequence
from typing import NoReturn

# Commands in the order `--help` lists them; each module has add_parser(subparsers).
COMMANDS = (
    "ingest",
    "site",
    "fit",
    "tune",
    "study",
    "train_agent",
    "evaluate_controller",
    "act",
    "serve",
    "registry",
    "demo",
    "fleet",
    "story",
)


class UsageError(Exception):
    """Bad input the user can fix; printed as one line, exit code 2."""


def bad_input_errors() -> tuple[type[BaseException], ...]:
    """Exception types that mean "the input is wrong", whichever command raised them.
    Imported on use: the modules that define them are the commands' own dependencies."""
    from pipeline.services.ports import PortInUse
    from pipeline.site.config import SiteFileError
    from pipeline.trends.read import TrendFileError

    return (UsageError, SiteFileError, TrendFileError, PortInUse)


class OneLineParser(argparse.ArgumentParser):
    """argparse with errors as one line (`thermopilot fit: error: ...`), exit code 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


MAX_DAYS = 36_600  # a hundred years: more is a typo, and overflows pandas' timestamps
MAX_SEED = 2**32 - 1  # numpy's and torch's seeds


def days(text: str) -> float:
    """An argparse type: a finite number of days in (0, MAX_DAYS]."""
    value = positive_float(text)
    if value > MAX_DAYS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_DAYS} days, got {text!r}")
    return value


def whole_days(text: str) -> int:
    """An argparse type: a whole number of days in [1, MAX_DAYS]."""
    value = bounded_int(1, MAX_DAYS)(text)
    return value


def seed(text: str) -> int:
    """An argparse type: a seed in [0, 2**32 - 1]."""
    return bounded_int(0, MAX_SEED)(text)


def bounded_int(lo: int, hi: int):  # type: ignore[no-untyped-def]
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo}, {hi}], got {text!r}")
        return value

    parse.__name__ = "whole number"
    return parse


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0 (so `inf`, `nan` and `0` are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or (`command`, as typed) of that one alone: a command then
    imports only its own module, not the others' dependencies (start-up time)."""
    parser = OneLineParser(
        prog="thermopilot",
        description="BMS trend logs -> clean data -> physics-informed zone model -> controller",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    module = _module_of(command)
    for name in (module,) if module else COMMANDS:
        importlib.import_module(f"pipeline.cli.{name}").add_parser(sub)
    return parser


def _module_of(command: str | None) -> str | None:
    """The module of a command as typed (`train-agent` -> train_agent), if it is one."""
    name = (command or "").replace("-", "_")
    return name if name in COMMANDS and command == name.replace("_", "-") else None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or a one-line argument error (2)
        return int(e.code or 0)
    try:
        from pipeline.cli import outputs

        outputs.check(args)  # before the work: a bad output path is not found after it
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if not isinstance(e, bad_input_errors()):
            raise  # a bug: the traceback is the useful report
        first = (str(e).splitlines() or [type(e).__name__])[0]
        print(f"thermopilot {args.command}: error: {first}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

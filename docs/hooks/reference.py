"""MkDocs hook: the reference pages are written from the code at build time, so they cannot
drift from it. A page holding `<!-- reference:site-file -->` gets the site-file tables from the
pydantic models (`pipeline/site/config.py`, field docstrings as descriptions); one holding
`<!-- reference:cli -->` gets every command's `--help` from the argparse parsers."""

from __future__ import annotations

import argparse
import types
import typing
from typing import Any

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

MARKERS = {
    "<!-- reference:site-file -->": "site_file_markdown",
    "<!-- reference:cli -->": "cli_markdown",
    "<!-- reference:benchmarks -->": "benchmarks_markdown",
}


def on_page_markdown(markdown: str, **_: Any) -> str:
    for marker, fn in MARKERS.items():
        if marker in markdown:
            markdown = markdown.replace(marker, globals()[fn]())
    return markdown


# ---------------------------------------------------------------- the site file


def _type_name(t: Any) -> str:
    origin = typing.get_origin(t)
    if origin is typing.Literal:
        return " \\| ".join(f"`{a!r}`".replace("'", '"') for a in typing.get_args(t))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(t))
    if origin in (tuple, list):
        args = [a for a in typing.get_args(t) if a is not Ellipsis]
        return f"list of {_type_name(args[0])}" if args else "list"
    if origin is dict:
        k, v = typing.get_args(t)
        return f"table of {_type_name(v)}"
    if t is type(None):
        return "absent"
    return {"str": "string", "float": "number", "int": "integer", "bool": "boolean"}.get(
        getattr(t, "__name__", str(t)), getattr(t, "__name__", str(t))
    )


def _default(field: Any) -> str:
    if field.is_required():
        return "**required**"
    d = field.default if field.default is not PydanticUndefined else field.default_factory()
    if d is None:
        return "absent"
    if isinstance(d, BaseModel):
        return "(table)"
    if isinstance(d, str):
        return f'`"{d}"`'
    if isinstance(d, tuple):
        d = list(d)
    return f"`{d}`".replace("'", '"')


def _bounds(field: Any) -> str:
    parts = []
    for m in field.metadata:
        for attr, sym in (("ge", "≥"), ("gt", ">"), ("le", "≤"), ("lt", "<")):
            v = getattr(m, attr, None)
            if v is not None:
                parts.append(f"{sym} {v}")
        if getattr(m, "pattern", None):
            parts.append(f"matches `{m.pattern}`")
        if getattr(m, "min_length", None):
            parts.append("not empty")
    return "; ".join(parts)


def _one_line(text: str | None) -> str:
    return " ".join((text or "").split())


def _table(model: type[BaseModel]) -> list[str]:
    rows = ["| key | type | default | description |", "| --- | --- | --- | --- |"]
    for name, field in model.model_fields.items():
        if field.exclude:
            continue
        desc = _one_line(field.description)
        bounds = _bounds(field)
        rows.append(
            f"| `{name}` | {_type_name(field.annotation)} | {_default(field)} | "
            f"{desc}{f' ({bounds})' if bounds else ''} |"
        )
    return rows


def site_file_markdown() -> str:
    from pipeline.site.config import PointSpec, Regime, SiteConfig
    from pipeline.site.units import ROLES, UNIT_QUANTITY

    out: list[str] = []
    for name, field in SiteConfig.model_fields.items():
        if field.exclude:
            continue
        ann = field.annotation
        sub = None
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            header, sub = f"[{name}]", ann
        elif name == "points":
            header, sub = "[points.ROLE]", PointSpec
        elif name == "regimes":
            header, sub = "[[regimes]]", Regime
        else:
            header = name
        out += [f"## `{header}`", "", _one_line(field.description) + ".", ""]
        if sub is not None:
            if sub.__doc__ and sub.__doc__ is not BaseModel.__doc__:
                out += [_one_line(sub.__doc__), ""]
            out += [*_table(sub), ""]
        if name == "points":
            out += [
                "Roles (the clean table's column, the plausible range in SI units when the",
                "point states none, and how samples are held):",
                "",
                "| role | quantity | clean column | default range | kind |",
                "| --- | --- | --- | --- | --- |",
                *[
                    f"| `{r}` | {q} | `{col}` | {lo:g} .. {hi:g} | {kind} |"
                    for r, (q, col, (lo, hi), kind) in ROLES.items()
                ],
                "",
                "Units: " + ", ".join(f"`{u}` ({q})" for u, q in UNIT_QUANTITY.items()) + ".",
                "",
            ]
    return "\n".join(out)


# ---------------------------------------------------------------- the command line


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _help_blocks(parser: argparse.ArgumentParser, depth: int) -> list[str]:
    out = [
        f"{'#' * depth} `{parser.prog}`",
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
        "",
    ]
    for child in _subparsers(parser).values():
        out += _help_blocks(child, min(depth + 1, 4))
    return out


def cli_markdown() -> str:
    import os

    from pipeline.cli import COMMANDS, build_parser

    os.environ.setdefault("COLUMNS", "100")  # argparse wraps to the terminal: a fixed width
    out: list[str] = []
    for module in COMMANDS:
        command = module.replace("_", "-")
        for child in _subparsers(build_parser(command)).values():
            out += _help_blocks(child, 2)
    return "\n".join(out)


# ---------------------------------------------------------------- the benchmarks


def benchmarks_markdown() -> str:
    """Every benchmark's latest page (written by the benchmark itself), or a line saying it
    has not been recorded since pages were written by the benchmarks."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out: list[str] = []
    # bench_*: measurements; choose_*: settings chosen on validation data, with their table
    scripts = [
        *(root / "benchmarks").glob("bench_*.py"),
        *(root / "benchmarks").glob("choose_*.py"),
    ]
    for script in sorted(scripts):
        page = root / "docs" / "benchmarks" / f"{script.stem}.md"
        doc = (script.read_text().split('"""')[1].strip().splitlines() or [""])[0]
        out += [f"## `{script.name}`", "", doc, ""]
        if page.exists():
            out += [page.read_text().replace("### ", "#### ", 1), ""]
        else:
            out += [
                f"No run recorded yet: `make bench` or `.venv/bin/python benchmarks/{script.name}`.",
                "",
            ]
    return "\n".join(out)

"""What we know about a raw file before DuckDB reads it: its hash, its header and dialect,
where its empty lines are (DuckDB skips them, the line numbers must not), and whether its last
line was cut short. One streaming pass; memory does not grow with the file.
"""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.trends.clean_table import file_sha256
from pipeline.trends.errors import TrendFileError

BLOCK = 1 << 20
HEAD_BYTES = 1 << 16  # enough for the header and the lines the delimiter is sniffed from
_EMPTY_LINE = re.compile(rb"\n(?=\r?\n)")  # a newline followed by an empty line
_ANY_EMPTY_LINE = re.compile(rb"\n\r?\n")  # whether a block has one: one pass over it


@dataclass(frozen=True)
class Source:
    path: Path
    sha256: str
    mtime: dt.datetime
    kind: str  # "csv" or "parquet"
    delimiter: str = ","
    header: list[str] = field(default_factory=list)  # column names, stripped, in file order
    empty_lines: list[int] = field(default_factory=list)  # physical line numbers
    truncated: bool = False  # the last line has no newline and fewer fields than the header


def check_readable(path: Path) -> None:
    """A path that is no file at all is refused with one line, before anything is read."""
    if not path.exists():
        raise TrendFileError(path, None, "file not found")
    if path.is_dir():
        raise TrendFileError(path, None, "is a directory (expected a CSV or parquet file)")
    try:
        with path.open("rb"):
            pass
    except OSError as e:
        raise TrendFileError(path, None, f"cannot be opened ({e.strerror})") from e


def inspect(path: Path, delimiter: str | None) -> Source:
    check_readable(path)
    mtime = dt.datetime.fromtimestamp(path.stat().st_mtime, tz=dt.UTC)
    if path.suffix.lower() == ".parquet":
        return Source(path, file_sha256(path), mtime, "parquet")
    digest, head, tail, empty = _scan(path)
    if not head.strip():
        raise TrendFileError(path, None, "file is empty (expected a header line and data rows)")
    text = _decode_head(path, head)
    delim = delimiter or sniff_delimiter(text)
    header = _header(text, delim)
    truncated = (
        bool(tail) and not tail.endswith((b"\n", b"\r")) and _fields(tail, delim) < len(header)
    )
    return Source(path, digest, mtime, "csv", delim, header, empty, truncated)


def _scan(path: Path) -> tuple[str, bytes, bytes, list[int]]:
    """sha256, the first bytes, the last line, and the physical numbers of empty lines (looked
    for in a second pass only where the first saw one: nearly every export has none)."""
    h = hashlib.sha256()
    head, tail2, any_empty = b"", b"", False
    with path.open("rb") as f:
        for block in iter(lambda: f.read(BLOCK), b""):
            h.update(block)
            head = head or block[:HEAD_BYTES]
            if not any_empty:
                seam = tail2 + block[:2]  # an empty line may straddle two blocks
                any_empty = bool(_ANY_EMPTY_LINE.search(block) or _ANY_EMPTY_LINE.search(seam))
            tail2 = (tail2 + block)[-2:]
    tail = _last_line(path) if head else b""
    return h.hexdigest(), head, tail, _empty_line_numbers(path) if any_empty else []


def _empty_line_numbers(path: Path) -> list[int]:
    carry, empty = b"", []
    newlines = 0  # newlines before the current window
    with path.open("rb") as f:
        for block in iter(lambda: f.read(BLOCK), b""):
            window = carry + block  # the carry lets an empty line straddle two blocks
            if _ANY_EMPTY_LINE.search(window):
                empty += _empty_lines(window, len(carry), newlines)
            newlines += window.count(b"\n") - window[-2:].count(b"\n")
            carry = window[-2:]
    return empty


def _empty_lines(window: bytes, fresh_from: int, newlines_before: int) -> list[int]:
    """Line numbers of the empty lines whose terminating newline lies at or after `fresh_from`
    (so a line straddling two windows is counted once)."""
    out, pos, count = [], 0, newlines_before
    for m in _EMPTY_LINE.finditer(window):
        end = m.start() + (1 if window[m.start() + 1 : m.start() + 2] == b"\n" else 2)
        count += window.count(b"\n", pos, m.start() + 1)
        pos = m.start() + 1
        if end >= fresh_from:
            out.append(count + 1)
    return out


def _last_line(path: Path) -> bytes:
    with path.open("rb") as f:
        f.seek(max(0, path.stat().st_size - HEAD_BYTES))
        return f.read().rsplit(b"\n", 1)[-1]


def _decode_head(path: Path, head: bytes) -> str:
    cut = head if len(head) < HEAD_BYTES else head[: head.rfind(b"\n") + 1] or head
    try:
        return cut.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = cut[: e.start].count(b"\n") + 1
        raise TrendFileError(path, line, "not UTF-8 text (expected a CSV export)") from e


def sniff_delimiter(text: str) -> str:
    head = "\n".join(text.splitlines()[:20])
    try:
        return csv.Sniffer().sniff(head, delimiters=",;\t|").delimiter
    except csv.Error:
        return ","


def _header(text: str, delimiter: str) -> list[str]:
    first = text.splitlines()[0] if text.splitlines() else ""
    names = [c.strip() for c in next(csv.reader([first], delimiter=delimiter), [])]
    # pandas' names for blank and repeated headers, so messages read as they always did
    out: list[str] = []
    for i, name in enumerate(names):
        name = name or f"Unnamed: {i}"
        base, k = name, 0
        while name in out:
            k += 1
            name = f"{base}.{k}"
        out.append(name)
    return out


def _fields(line: bytes, delimiter: str) -> int:
    text = line.decode("utf-8", errors="replace").rstrip("\r")
    return len(next(csv.reader([text], delimiter=delimiter), []))

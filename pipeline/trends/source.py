"""What we know about a raw file before DuckDB reads it: its hash, its header and dialect,
where its empty lines are (DuckDB skips them, the line numbers must not), and whether its last
line was cut short. One streaming pass; memory does not grow with the file.

Every input is first read once into a snapshot (`snapshot`): a regular file, a pipe or a
process substitution alike, hashed while it is copied, with a size limit. Everything after
reads the snapshot, so a file that changes under the reader is ingested as it was read, never
half-and-half, and the hash is of the bytes that were ingested. Devices, sockets and
directories are refused with one line; so is binary data where a text export is expected.
"""

from __future__ import annotations

import csv
import datetime as dt
import errno
import hashlib
import os
import re
import select
import stat
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.trends.clean_table import file_sha256
from pipeline.trends.errors import TrendFileError

BLOCK = 1 << 20
HEAD_BYTES = 1 << 16  # enough for the header and the lines the delimiter is sniffed from
MAX_HEADER_BYTES = 1 << 22  # a header line longer than 4 MiB is not an export's header
STREAM_IDLE_S = 30.0  # a pipe that sends nothing for this long is given up on
PART_PREFIX = ".part-"  # snapshots being written: .part-<pid>-<random>
_EMPTY_LINE = re.compile(rb"\n(?=\r?\n)")  # a newline followed by an empty line
_ANY_EMPTY_LINE = re.compile(rb"\n\r?\n")  # whether a block has one: one pass over it


@dataclass(frozen=True)
class Source:
    path: Path  # what the user named (messages name it)
    sha256: str
    mtime: dt.datetime
    kind: str  # "csv" or "parquet"
    delimiter: str = ","
    header: list[str] = field(default_factory=list)  # column names, stripped, in file order
    empty_lines: list[int] = field(default_factory=list)  # physical line numbers
    truncated: bool = False  # the last line has no newline and fewer fields than the header
    data: Path | None = None  # the bytes that are read: the snapshot (None: `path` itself)
    newline: str = "\n"  # "\r": an old Mac export, lines ended by CR alone
    raw_header: list[str] = field(default_factory=list)  # names as written (repeats kept)

    @property
    def read_path(self) -> Path:
        return self.data or self.path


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


def _kind(path: Path) -> str:
    """ "file" or "stream"; anything else is refused with one line, before it is opened."""
    try:
        mode = path.stat().st_mode  # follows symlinks: a link to /dev/zero is a device
    except OSError as e:
        raise TrendFileError(path, None, f"cannot be read ({e.strerror})") from e
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISFIFO(mode):
        return "stream"
    what = "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket or special file"
    raise TrendFileError(
        path, None, f"is {what}, not a file or a stream (expected a CSV or parquet export)"
    )


def snapshot(path: Path, into: Path, max_mb: float) -> tuple[Path, str, dt.datetime]:
    """Read `path` once into a new file under `into`, hashing while copying, and fsync it.
    Returns (snapshot, sha256, modification time). Refuses, with one line naming `path`, what
    is not a file or a stream, more than `max_mb` MiB, NUL bytes in a text export, and a pipe
    idle for STREAM_IDLE_S. The caller renames the snapshot into place or removes it."""
    if not path.exists():
        raise TrendFileError(path, None, "file not found")
    if path.is_dir():
        raise TrendFileError(path, None, "is a directory (expected a CSV or parquet file)")
    kind = _kind(path)
    binary_ok = path.suffix.lower() == ".parquet"
    mtime = (
        dt.datetime.fromtimestamp(path.stat().st_mtime, tz=dt.UTC)
        if kind == "file"
        else dt.datetime.now(dt.UTC)
    )
    into.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f"{PART_PREFIX}{os.getpid()}-", dir=into)
    tmp = Path(tmp_name)
    h, n, max_bytes = hashlib.sha256(), 0, int(max_mb * 2**20)
    try:
        with os.fdopen(fd, "wb") as out:
            for block in _blocks(path, kind):
                n += len(block)
                if n > max_bytes:
                    raise TrendFileError(
                        path,
                        None,
                        f"larger than the limit of {max_mb:g} MiB "
                        "([trends] max_file_mb); split the export or raise the limit",
                    )
                if not binary_ok and b"\0" in block:
                    raise TrendFileError(
                        path,
                        None,
                        "holds NUL bytes: binary data, not a text export (a UTF-16 file? "
                        "save it as UTF-8)",
                    )
                h.update(block)
                out.write(block)
            out.flush()
            os.fsync(out.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp, h.hexdigest(), mtime


def _blocks(path: Path, kind: str):  # type: ignore[no-untyped-def]
    """The bytes of a file, or of a pipe as they arrive (a FIFO with no writer is empty)."""
    if kind == "file":
        try:
            f = path.open("rb")
        except OSError as e:
            raise TrendFileError(path, None, f"cannot be opened ({e.strerror})") from e
        with f:
            yield from iter(lambda: f.read(BLOCK), b"")
        return
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO with no writer must not block
    try:
        while True:
            try:  # no writer (yet, or any more): b"" at once, the end of the stream
                block = os.read(fd, BLOCK)
            except OSError as e:
                if e.errno != errno.EAGAIN:  # a writer, no data yet: wait for it, bounded
                    raise TrendFileError(path, None, f"cannot be read ({e.strerror})") from e
                if not select.select([fd], [], [], STREAM_IDLE_S)[0]:
                    raise TrendFileError(
                        path, None, f"the stream sent nothing for {STREAM_IDLE_S:g} s"
                    ) from None
                continue
            if not block:
                return
            yield block
    finally:
        os.close(fd)


def remove_stale_parts(folder: Path) -> None:
    """Snapshots left by a process that died mid-copy (its pid no longer runs)."""
    for part in folder.glob(f"{PART_PREFIX}*"):
        pid = part.name[len(PART_PREFIX) :].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            part.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def inspect(
    path: Path,
    delimiter: str | None,
    data: Path | None = None,
    sha256: str | None = None,
    mtime: dt.datetime | None = None,
) -> Source:
    """What `path` holds; with `data` (its snapshot), what the snapshot holds, named `path`."""
    read = data or path
    check_readable(read)
    mtime = mtime or dt.datetime.fromtimestamp(read.stat().st_mtime, tz=dt.UTC)
    if path.suffix.lower() == ".parquet" or read.suffix.lower() == ".parquet":
        return Source(path, sha256 or file_sha256(read), mtime, "parquet", data=data)
    digest, head, tail, empty = _scan(read)
    if not head.strip():
        raise TrendFileError(path, None, "file is empty (expected a header line and data rows)")
    newline = "\r" if b"\r" in head and b"\n" not in head else "\n"
    if newline == "\r":  # CR alone ends each line: its last line and empty lines by CR
        tail, empty = _last_line(read, b"\r"), _empty_cr_lines(read)
    text = _decode_head(path, _head_line(read, head, path))
    delim = delimiter or sniff_delimiter(text)
    raw = _raw_header(text, delim)
    header = _header(raw)
    truncated = (
        bool(tail) and not tail.endswith((b"\n", b"\r")) and _fields(tail, delim) < len(header)
    )
    return Source(path, digest, mtime, "csv", delim, header, empty, truncated, data, newline, raw)


def _empty_cr_lines(path: Path) -> list[int]:
    """Physical numbers of the empty lines of a CR-only file: a CR right after a CR ends an
    empty line (line 1, the header, is never one, as in the LF case)."""
    empty, crs, prev_cr = [], 0, False
    with path.open("rb") as f:
        for block in iter(lambda: f.read(BLOCK), b""):
            for m in re.finditer(b"\r", block):
                p = m.start()
                if crs and (block[p - 1] == 13 if p else prev_cr):
                    empty.append(crs + 1)
                crs += 1
            prev_cr = block.endswith(b"\r")
    return empty


def _head_line(read: Path, head: bytes, path: Path) -> bytes:
    """The first bytes, extended to the whole header line where it is longer than HEAD_BYTES
    (a wide export's header can be), up to MAX_HEADER_BYTES."""
    if b"\n" in head or b"\r" in head or len(head) < HEAD_BYTES:
        return head
    with read.open("rb") as f:
        line = f.readline(MAX_HEADER_BYTES + 1)
    if len(line) > MAX_HEADER_BYTES:
        raise TrendFileError(
            path, 1, f"the header line is longer than {MAX_HEADER_BYTES >> 20} MiB"
        )
    return line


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


def _last_line(path: Path, newline: bytes = b"\n") -> bytes:
    with path.open("rb") as f:
        f.seek(max(0, path.stat().st_size - HEAD_BYTES))
        return f.read().rsplit(newline, 1)[-1]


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


def _raw_header(text: str, delimiter: str) -> list[str]:
    first = text.splitlines()[0] if text.splitlines() else ""
    return [c.strip() for c in next(csv.reader([first], delimiter=delimiter), [])]


def _header(names: list[str]) -> list[str]:
    # pandas' names for blank and repeated headers, so messages read as they always did
    out: list[str] = []
    taken: set[str] = set()
    for i, name in enumerate(names):
        name = name or f"Unnamed: {i}"
        base, k = name, 0
        while name in taken:
            k += 1
            name = f"{base}.{k}"
        out.append(name)
        taken.add(name)
    return out


def _fields(line: bytes, delimiter: str) -> int:
    text = line.decode("utf-8", errors="replace").rstrip("\r")
    return len(next(csv.reader([text], delimiter=delimiter), []))

"""What is read of a raw export: the file into DuckDB (its reader, in parallel), each record's
timestamp and cells parsed, and the raw texts the checks and the quarantine need.

  _read / _numbered / _rec
                 one row per record: the timestamp as naive local time or as an instant with
                 an offset, each mapped cell as a number, and the raw texts (a wide file's only
                 in the records where something does not parse, `texts`); _numbered numbers
                 the records (`rec`), _rec leaves out the blank ones
  _text          a wide file's every text, read again where a quarantined record needs them
  _empty         the empty lines DuckDB skips, so that line numbers stay the file's
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import Any

import duckdb

from pipeline.site.config import SiteConfig
from pipeline.trends import timestamps as tsql
from pipeline.trends.errors import TrendFileError
from pipeline.trends.source import Source
from pipeline.trends.timestamps import sql_str


def ident(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


@dataclass(frozen=True)
class Cell:
    """A mapped point as staged: `x{i}` its raw text in _rec, `s{i}` its SI value in _staged."""

    i: int
    point: str
    role: str
    unit: str
    lo: float
    hi: float


def cells_of(src: Source, site: SiteConfig) -> list[Cell]:
    """Wide: one cell per mapped column present in the file. Long: one cell per mapped point
    (the record's point decides which applies)."""
    specs = [(role, spec) for role, spec in site.points.items()]
    if site.trends.shape == "wide":
        columns = _columns(src, site)
        at = {c: i for i, c in enumerate(columns)}
        specs = sorted((rs for rs in specs if rs[1].column in at), key=lambda rs: at[rs[1].column])
    return [
        Cell(i, spec.column, role, spec.unit, *site.plausible_range(role))
        for i, (role, spec) in enumerate(specs)
    ]


def _columns(src: Source, site: SiteConfig) -> list[str]:
    if src.kind == "csv":
        return src.header
    return [r[0] for r in _describe(src)]


def _describe(src: Source) -> list[tuple[str, str]]:
    """(name, type) of a parquet file's columns."""
    return list(_parquet_schema(str(src.read_path), src.sha256))


@functools.lru_cache(maxsize=8)
def _parquet_schema(path: str, sha256: str) -> tuple[tuple[str, str], ...]:
    """Cached by content: the reader asks for the schema several times per file."""
    try:
        with duckdb.connect() as con:
            rows = con.execute(f"describe select * from read_parquet({sql_str(path)})").fetchall()
    except duckdb.Error as e:
        raise TrendFileError(path, None, f"not a readable parquet file ({_first(e)})") from e
    return tuple((str(r[0]), str(r[1])) for r in rows)


def _first(e: BaseException) -> str:
    return (str(e).splitlines() or [type(e).__name__])[0]


def _reader(src: Source) -> str:
    """The table function that reads the file; CSV columns are named c0, c1, ... by position."""
    path = sql_str(str(src.read_path))
    if src.kind == "parquet":
        return f"read_parquet({path})"
    cols = ", ".join(f"'c{i}': 'VARCHAR'" for i in range(len(src.header)))
    newline = ", new_line = '\\r'" if src.newline == "\r" else ""
    return (
        f"read_csv({path}, header = false, skip = 1, delim = {sql_str(src.delimiter)}{newline}, "
        "quote = '\"', escape = '\"', null_padding = true, auto_detect = false, "
        f"columns = {{{cols}}})"
    )


def _col(src: Source, name: str) -> str:
    """SQL for a column of the file by its header name, as text."""
    if src.kind == "csv":
        return f"c{src.header.index(name)}"
    return f"cast({ident(name)} as varchar)"


def _require_columns(src: Source, site: SiteConfig, needed: list[str], what: str) -> None:
    repeated = {c: src.raw_header.count(c) for c in needed if src.raw_header.count(c) > 1}
    if repeated:
        c, n = next(iter(repeated.items()))
        where = [i + 1 for i, h in enumerate(src.raw_header) if h == c]
        raise TrendFileError(
            src.path,
            1,
            f"column {c!r} appears {n} times in the header (columns "
            f"{', '.join(map(str, where))}): which one holds the point is ambiguous",
        )
    columns = _columns(src, site)
    missing = [c for c in needed if c not in columns]
    if missing:
        found = ", ".join(repr(c) for c in columns[:8])
        hint = " — only one column was found: is the delimiter right?" if len(columns) == 1 else ""
        raise TrendFileError(
            src.path,
            1,
            f"missing {what} column(s) {', '.join(map(repr, missing))}; found {found}{hint}",
        )


def _time_sql(src: Source, site: SiteConfig, guessed: str | None) -> tuple[str, str, str, str]:
    """(raw text, typed column for the inner select, naive local, UTC instant) of the time
    column; typed parquet columns are taken as they are."""
    name = site.trends.time_column
    raw = _col(src, name)
    if src.kind == "parquet":
        kind = dict(_describe(src))[name].upper()
        if "WITH TIME ZONE" in kind or kind.startswith("TIMESTAMPTZ"):
            typed = f"cast({ident(name)} as timestamptz) as typed_ts"
            return raw, typed, "null::timestamp", "typed_ts"
        if kind.startswith(("TIMESTAMP", "DATE")):
            typed = f"cast({ident(name)} as timestamp) as typed_ts"
            return raw, typed, "typed_ts", "null::timestamptz"
    naive, utc = tsql.parse_sql("tts", site.trends.time_format, guessed)
    return raw, "null as typed_ts", naive, utc


# DuckDB's CSV reader holds every column of a chunk (2,048 rows) per thread: a very wide
# export needs about this much working memory per column (3,000 columns: 750 MiB)
BYTES_PER_COLUMN = 256 << 10
_UNITS = {"B": 1, "KiB": 1 << 10, "MiB": 1 << 20, "GiB": 1 << 30, "TiB": 1 << 40}


def _ensure_memory_for(con: Any, columns: int) -> None:
    """Raise (never lower) DuckDB's memory limit for a file this wide."""
    need = columns * BYTES_PER_COLUMN
    text = str(con.execute("select current_setting('memory_limit')").fetchone()[0])
    number, _, unit = text.partition(" ")
    try:
        have = float(number) * _UNITS.get(unit, 1)
    except ValueError:
        return
    if need > have:
        con.execute(f"set memory_limit = '{need >> 20}MB'")


def create_rec(con: Any, src: Source, site: SiteConfig, cells: list[Cell]) -> None:
    t = site.trends
    if src.kind == "csv":
        _ensure_memory_for(con, len(src.header))
    if t.shape == "wide":
        # the mapped point columns are present (cells_of); named twice, one is ambiguous
        _require_columns(src, site, [t.time_column, *(c.point for c in cells)], "time")
        if not cells:
            want = ", ".join(repr(s.column) for s in site.points.values())
            raise TrendFileError(
                src.path,
                1,
                f"none of site {site.site.name!r}'s point columns ({want}) are in this file — "
                "a file of another site, or the wrong site file?",
            )
        selects = [f"{_col(src, c.point)} as x{c.i}" for c in cells]
        # the number each cell holds, cast once, here (the read runs on every thread)
        selects += [f"try_cast({_col(src, c.point)} as double) as v{c.i}" for c in cells]
    else:
        _require_columns(src, site, [t.time_column, t.point_column, t.value_column], "long-format")
        selects = [
            f"trim({_col(src, t.point_column)}) as point",
            f"{_col(src, t.value_column)} as x",
        ]
        selects += [f"try_cast({_col(src, t.value_column)} as double) as v"]
    raw, typed, naive, utc = _time_sql(src, site, _guess(con, src, site))
    every = [raw] + [_col(src, c) for c in _columns(src, site) if _col(src, c) != raw]
    blank = " and ".join(f"coalesce(trim({c}), '') = ''" for c in every)
    # nearly every record starts with a visible character: only the others are looked at whole
    blank = f"case when ascii({raw}) > 32 then false else {blank} end"
    # read in parallel, in file order: a record's number is its row id (a row_number() window
    # would read the file on one thread); blank records are kept here and skipped by _rec
    read = f"""
        select raw_ts, {naive} as naive, {utc} as utc_off, * exclude (raw_ts, tts, typed_ts)
        from (
            select {raw} as raw_ts, trim({raw}) as tts, {typed}, {", ".join(selects)},
                   {blank} as blank
            from {_reader(src)}
        )
    """
    if t.shape == "wide":
        # a wide file's texts only in the records where something does not parse (`texts`):
        # all the checks need of them, and the quarantine's text of most bad records; storing
        # every text costs more than the rest of the read. Another quarantined record's are
        # read again (create_texts).
        odd = " or ".join(
            ["naive is null and utc_off is null"] + [f"v{c.i} is null" for c in cells]
        )
        xs = ", ".join(f"x{c.i}" for c in cells)
        read = f"""
            select case when texts then raw_ts end as raw_ts, * exclude (raw_ts, {xs}),
                   {", ".join(f"case when texts then x{c.i} end as x{c.i}" for c in cells)}
            from (select *, ({odd}) as texts from ({read}))
        """
    sql = f"create or replace temp table _read as {read}"
    try:
        con.execute(sql)
    except duckdb.Error as e:
        raise _read_error(src, e) from e
    # every record numbered (blank ones too: stage's _skip steps over them), then _rec
    con.execute(
        f"create or replace temp view _numbered as select {_rec_sql(con, '_read')} as rec, * "
        "from _read"
    )
    con.execute(
        "create or replace temp view _rec as select * exclude (blank) from _numbered where not blank"
    )
    if src.empty_lines:
        _create_empty_lines(con, src.empty_lines)


def _rec_sql(con: Any, table: str) -> str:
    """SQL: a record's number (1, 2, ...) in a table the file was read into, in file order."""
    # row ids count from an offset inside a transaction, and are consecutive in file order
    first, last, n = con.execute(f"select min(rowid), max(rowid), count(*) from {table}").fetchone()
    if n and last - first + 1 == n:
        return f"rowid + {1 - int(first)}"
    return "row_number() over (order by rowid)"


def create_texts(con: Any, src: Source, site: SiteConfig, cells: tuple[Cell, ...]) -> None:
    """_text: every record's texts (rec, raw_ts, x{i}) as _read would hold them all: the file
    read again, for the raw text of its quarantined records."""
    raw = _col(src, site.trends.time_column)
    texts = ", ".join([f"{raw} as raw_ts"] + [f"{_col(src, c.point)} as x{c.i}" for c in cells])
    con.execute(f"create or replace temp table _text_read as select {texts} from {_reader(src)}")
    con.execute(
        "create or replace temp view _text as "
        f"select {_rec_sql(con, '_text_read')} as rec, * from _text_read"
    )


def _guess(con: Any, src: Source, site: SiteConfig) -> str | None:
    """Without a declared time format: the format of the first non-ISO values, if any."""
    if site.trends.time_format:
        return None
    try:
        rows = con.execute(
            f"select {_col(src, site.trends.time_column)} from {_reader(src)} limit 200"
        ).fetchall()
    except duckdb.Error as e:
        raise _read_error(src, e) from e
    return tsql.guess_format(str(r[0]) for r in rows if r[0] is not None)


def _read_error(src: Source, e: duckdb.Error) -> TrendFileError:
    text = str(e)
    m = re.search(r"Line: (\d+)", text)
    line = int(m.group(1)) if m else None
    if "unicode" in text.lower() or "utf-8" in text.lower():
        return TrendFileError(src.path, line, "not UTF-8 text (expected a CSV export)")
    detail = next((ln.strip() for ln in text.splitlines()[1:] if "Expected" in ln), _first(e))
    return TrendFileError(src.path, line, f"malformed CSV: {detail}")


def _create_empty_lines(con: Any, empty: list[int]) -> None:
    """DuckDB skips empty lines: for each, how many records precede it, so that a record's
    line is rec + 1 (header) + the empty lines before it."""
    # consecutive empty lines share `records_before`: keep the count after the last of them
    rows = list({line - 2 - j: j + 1 for j, line in enumerate(empty)}.items())
    con.execute("create or replace temp table _empty (records_before bigint, n bigint)")
    con.executemany("insert into _empty values (?, ?)", rows)


def require_timestamps(con: Any, src: Source, site: SiteConfig) -> None:
    """A file none of whose timestamps reads is unreadable, not a file of quarantined lines."""
    parsed, total = con.execute(
        "select count(*) filter (where naive is not null or utc_off is not null), count(*) "
        "from _rec"
    ).fetchone()
    if total and not parsed:
        first = con.execute("select raw_ts from _rec order by rec limit 1").fetchone()[0]
        fmt = site.trends.time_format
        want = f"format {fmt!r}" if fmt else "ISO 8601 or one consistent date-time format"
        raise TrendFileError(
            src.path,
            2 if src.kind == "csv" else 1,
            f"no value of time column {site.trends.time_column!r} is a timestamp "
            f"(first: {first!r}; expected {want})",
        )


def points_found(
    con: Any, site: SiteConfig, cells: list[Cell], src: Source
) -> tuple[list[str], list[str]]:
    mapped = [s.column for s in site.points.values()]
    if site.trends.shape == "wide":
        found = sorted(c.point for c in cells)
    else:
        found = sorted(
            str(r[0])
            for r in con.execute(
                "select distinct point from _rec where point is not null"
            ).fetchall()
            if r[0] in mapped
        )
    return found, [p for p in mapped if p not in found]

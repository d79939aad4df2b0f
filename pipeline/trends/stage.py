"""Stage one raw export in DuckDB: read, parse and validate every record in SQL.

Temp tables (or views), one row per record (a line of the file, a row of a parquet):
  _rec      what was read (pipeline/trends/stage_read.py): the parsed timestamp and cells,
            and the raw texts
  _checked  the record on its own: line, UTC instant, SI values, the first reason it gives
  _staged   what it means: _checked with the reason it is quarantined (NULL: kept), the next
            record in time and whether another shares its instant. For a wide file whose
            kept records are in time order (nearly every export) both are views over _read
            and the next record is found by joins (_stage_in_order): no sort, no window.
`records_sql`, `long_samples_sql` and `quarantine_sql` select from them what goes to raw_trends
(raw_records, raw_long) and quarantine.

Reasons, first that applies: truncated_line; unparseable_timestamp / nonexistent_local_time;
unmapped_point (long files); unparseable_value / non_finite_value / out_of_range (in a wide
line: the first bad cell in column order); timestamp_in_future; timestamp_outside_file_span;
timestamp_implausible; missing_value (nothing read); then duplicate / duplicate_conflict among
the records left.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from typing import Any

from pipeline.site.config import SiteConfig
from pipeline.site.units import si_sql
from pipeline.trends import timestamps as tsql
from pipeline.trends.source import Source
from pipeline.trends.stage_read import (
    Cell,
    cells_of,
    create_rec,
    create_texts,
    points_found,
    require_timestamps,
)
from pipeline.trends.timestamps import sql_str

# a sample this far past "now" is a clock error, not a reading
FUTURE_TOLERANCE = dt.timedelta(hours=1)
# a timestamp this far outside the bulk of the file's samples is a glitch (e.g. 1970-01-01)
SPAN_TOLERANCE_DAYS = 2
# the span check needs a bulk to compare with
SPAN_MIN_RECORDS = 20
# repeated local times (autumn) as at most this many runs of records: ranges, not a join
MAX_RUNS = 64


@dataclass(frozen=True)
class Staged:
    source: Source
    shape: str
    cells: tuple[Cell, ...]  # wide: the mapped columns present, in file order
    rows_in: int
    rows_kept: int
    reasons: dict[str, int]
    points_found: list[str]
    points_missing: list[str]  # mapped points this file has no column (or no record) for
    sparse: tuple[int, ...] = ()  # wide cells with a next reading of their own (n{i}, _skip{i})
    in_order: bool = False  # _staged is a view of _checked (see _stage_in_order)
    texts: str = "_rec"  # where the quarantined records' raw texts are (_text: read again)

    @property
    def rows_quarantined(self) -> int:
        return self.rows_in - self.rows_kept


def stage(con: Any, src: Source, site: SiteConfig, now: dt.datetime | None = None) -> Staged:
    """Read and validate `src` into _rec and _staged (temp tables of `con`)."""
    shape = site.trends.shape
    wide = shape == "wide"
    cells = cells_of(src, site)
    create_rec(con, src, site, cells)
    require_timestamps(con, src, site)
    years = [
        int(r[0]) for r in con.execute("select distinct year(naive) from _rec").fetchall() if r[0]
    ]
    base, changes = tsql.transitions(site.site.timezone, years)
    now = now if now is not None else dt.datetime.now(dt.UTC)
    checked = _checked_sql(con, src, site, cells, base, changes, now)
    if wide:
        # nearly every export: its kept records in strictly increasing time in file order.
        # Then _checked need not be stored (a view over _read) and _staged is _checked with
        # its reasons, the next record being the next kept one in the file.
        con.execute(f"create or replace temp view _checked as {checked}")
        done = _stage_in_order(con, site, cells)
        if done is not None:
            return _result(con, src, site, cells, *done, in_order=True)
        con.execute("drop view _checked")
    con.execute(f"create or replace temp table _checked as {checked}")
    con.execute(_staged_sql(site, cells, wide))
    con.execute("drop table _checked")  # all it holds is in _staged now (memory)
    if con.execute("select count(*) from _staged where dup").fetchone()[0]:
        con.execute(_duplicates_sql(cells, wide))
        con.execute(_next_sql("n", wide))  # the next kept record, now that repeats are settled
    counts = dict(con.execute("select reason, count(*) from _staged group by reason").fetchall())
    kept = int(counts.pop(None, 0))
    sparse = _sparse_cells(con, cells, kept) if wide else ()
    for i in sparse:  # a cell some kept records leave empty: its own next reading
        con.execute(f"alter table _staged add column n{i} timestamptz")
        con.execute(_next_sql(f"n{i}", wide, f"s{i} is not null"))
    return _result(con, src, site, cells, {None: kept, **counts}, sparse)


def _result(
    con: Any,
    src: Source,
    site: SiteConfig,
    cells: list[Cell],
    counts: dict[str | None, int],
    sparse: tuple[int, ...],
    in_order: bool = False,
) -> Staged:
    """The Staged of a file whose _staged is built; `counts`: records per reason (None: kept)."""
    reasons = {str(k): int(v) for k, v in counts.items() if k is not None}
    rows_in = int(sum(counts.values()))
    kept = int(counts.get(None, 0))
    texts = "_rec"
    if site.trends.shape == "wide" and kept < rows_in and _texts_missing(con, in_order):
        create_texts(con, src, site, tuple(cells))
        texts = "_text"
    found, missing = points_found(con, site, cells, src)
    return Staged(
        src,
        site.trends.shape,
        tuple(cells),
        rows_in,
        kept,
        dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        found,
        missing,
        sparse,
        in_order,
        texts,
    )


def _texts_missing(con: Any, in_order: bool) -> bool:
    """Whether a quarantined record's texts are not in _read (every cell and the timestamp
    parsed: out of range, outside the span, a repeat, ...)."""
    bad = "select rec from _bad" if in_order else "select rec from _staged where reason is not null"
    return bool(
        con.execute(f"select count(*) from _rec where not texts and rec in ({bad})").fetchone()[0]
    )


def _stage_in_order(
    con: Any, site: SiteConfig, cells: list[Cell]
) -> tuple[dict[str | None, int], tuple[int, ...]] | None:
    """_staged as a view of _checked (a wide file's), where its kept records are in strictly
    increasing time in file order: what _staged_sql would store, without a sort or a
    window over the file, and the next kept record (`n`) left to the reader (records_sql and
    long_samples_sql, by _skip). The records per reason (None: kept) and the sparse cells, or
    None where the file is not in order (then _staged is left undone)."""
    empty = " or ".join(f"s{c.i} is null" for c in cells)
    floor = site.trends.min_timestamp_utc.isoformat()
    # one pass (on every thread): the span, whether any record has a reason (one that the
    # record gives, r0 or nothing read; or one of the span, then the first or the last of the
    # others lies outside it; or of the floor), and whether any cell may be sparse
    q1, q3, n, total, bad, holes = con.execute(
        f"""
        select q[1], q[2], n, total,
               bad > 0 or (n > {SPAN_MIN_RECORDS} and (lo < q[1] - {_reach_sql("q[1]", "q[2]")}
                                                    or hi > q[2] + {_reach_sql("q[1]", "q[2]")}))
                       or lo < timestamptz '{floor}',
               holes > 0
        from (select quantile_cont(ts_utc, [0.25, 0.75]) filter (where r0 is null) as q,
                     count(*) filter (where r0 is null) as n, count(*) as total,
                     min(ts_utc) filter (where r0 is null) as lo,
                     max(ts_utc) filter (where r0 is null) as hi,
                     count(*) filter (where r0 is not null or nothing) as bad,
                     count(*) filter (where r0 is null and not nothing and ({empty})) as holes
              from _checked)
        """
    ).fetchone()
    con.execute(
        "create or replace temp table _span as "
        "select ?::timestamptz as q1, ?::timestamptz as q3, ?::bigint as n",
        [q1, q3, n],
    )
    con.execute(  # the quarantined records (few) and why
        "create or replace temp table _bad as select rec, reason from ("
        f"select rec, {_late_reasons_sql(site)} as reason from _checked, _span "
        f"where {'true' if bad else 'false'}) where reason is not null"
    )
    counts: dict[str | None, int] = dict(
        con.execute("select reason, count(*) from _bad group by reason").fetchall()
    )
    kept = int(total) - sum(counts.values())
    counts[None] = kept
    keep = ", ".join(f"c.s{c.i}" for c in cells)
    reason, join = ("b.reason", "left join _bad b using (rec)") if bad else ("null::varchar", "")
    con.execute(
        f"create or replace temp view _staged as select c.rec, c.line, c.ts_utc, {keep}, "
        f"{reason} as reason, null::varchar as conflict_with, false as dup from _checked c {join}"
    )
    sparse = _sparse_cells(con, cells, kept) if holes else ()
    _create_skip(con, "_skip")
    # in order: every timed record after the one before (a streaming window in file order, on
    # one thread, but cheap), or else (a quarantined record out of order) each kept record
    # before the next kept one (joins)
    back = con.execute(
        "select count(*) filter (where ts_utc <= prev) from ("
        "select ts_utc, lag(ts_utc) over () as prev from _checked where ts_utc is not null)"
    ).fetchone()[0]
    if back:
        back = con.execute(
            f"select count(*) from ({_with_next_sql('_skip')}) where next_ts <= ts_utc"
        ).fetchone()[0]
    if back:
        con.execute("drop view _staged")
        return None
    for i in sparse:  # a cell some kept records leave empty: the next record that has one
        _create_skip(
            con, f"_skip{i}", f"select rec from _staged where reason is null and s{i} is null"
        )
    return counts, sparse


def _with_next_sql(skip: str, cell: int | None = None) -> str:
    """SQL: the kept records (with a value in `cell`) of a file _stage_in_order staged, with
    next_ts, the instant of the next such record: the next line, or the one after a run of
    other lines (`skip`). From _checked itself: what is not quarantined (_bad) is kept."""
    where = f"where s.s{cell} is not null" if cell is not None else ""
    return (
        f"select s.*, x.ts_utc as next_ts from _checked as s anti join _bad using (rec) "
        f"left join {skip} as k using (rec) "
        f"left join _checked as x on x.rec = coalesce(k.next_rec, s.rec + 1) {where}"
    )


def _create_skip(con: Any, table: str, more_gone: str | None = None) -> None:
    """`table`: (rec, next_rec) for each kept record whose next line is gone (blank, or
    quarantined, or one of `more_gone`, SQL giving recs): the line after that run of gone
    lines. Every other kept record's next is rec + 1."""
    more = f" union all {more_gone}" if more_gone else ""
    con.execute(
        f"""
        create or replace temp table {table} as
        with gone as (
            select rec from _numbered where blank
            union all
            select rec from _bad{more}
        )
        select min(rec) - 1 as rec, max(rec) + 1 as next_rec
        from (select rec, rec - row_number() over (order by rec) as run from gone)
        group by run
        """
    )


def _sparse_cells(con: Any, cells: list[Cell], kept: int) -> tuple[int, ...]:
    """Wide cells that some kept records leave empty (multi-rate exports)."""
    if not cells:
        return ()
    counts = con.execute(
        "select "
        + ", ".join(f"count(s{c.i}) filter (where reason is null)" for c in cells)
        + " from _staged"
    ).fetchone()
    return tuple(c.i for c, n in zip(cells, counts, strict=True) if int(n) < kept)


TEMP = (
    "_staged",
    "_checked",
    "_rec",
    "_numbered",
    "_read",
    "_empty",
    "_text",
    "_text_read",
    "_span",
    "_bad",
)


def drop(con: Any) -> None:
    """Drop the temp tables and views of `stage` (_staged and _checked are either; _skip and
    _skip{i} for each sparse cell)."""
    names = ", ".join(sql_str(n) for n in TEMP)
    for name, kind in con.execute(
        "select table_name, table_type from information_schema.tables "
        f"where table_name in ({names}) or regexp_full_match(table_name, '_skip[0-9]*')"
    ).fetchall():
        con.execute(f"drop {'view' if kind == 'VIEW' else 'table'} {name}")


# ---- what it means ---------------------------------------------------------------------------


def _second_occurrence_sql(con: Any, wide: bool, changes: list[tsql.Transition]) -> str:
    """SQL over `p.rec`: 2 where the record's local time in a repeated hour appeared before in
    the file (per point in long files), else 1. Written as ranges of records where those
    form a few runs (a file in time order: one run per repeated hour), so that _checked needs
    no join and keeps the records in file order; else a lookup (a join)."""
    repeated = tsql.in_windows_sql("naive", changes, skipped=False)
    if repeated == "false":
        return "1"
    occ = (
        f"select rec, row_number() over (partition by {'' if wide else 'point, '}naive "
        f"order by rec) > 1 as again from _rec where {repeated}"
    )
    runs = con.execute(
        f"""
        select min(rec), max(rec) from (
            select rec, again, row_number() over (order by rec)
                            - row_number() over (partition by again order by rec) as run
            from ({occ})
        ) where again group by run order by 1 limit {MAX_RUNS + 1}
        """
    ).fetchall()
    if len(runs) > MAX_RUNS:
        return f"(case when p.rec in (select rec from ({occ}) where again) then 2 else 1 end)"
    ranges = " or ".join(f"p.rec between {int(lo)} and {int(hi)}" for lo, hi in runs)
    return f"(case when {ranges} then 2 else 1 end)" if ranges else "1"


def _checked_sql(
    con: Any,
    src: Source,
    site: SiteConfig,
    cells: list[Cell],
    base: int,
    changes: list[tsql.Transition],
    now: dt.datetime,
) -> str:
    """_checked: each record's line, UTC instant, SI values and the first reason that the
    record itself gives (r0; the reasons that need the whole file come in _staged)."""
    wide = site.trends.shape == "wide"
    line = {"csv": "r.rec + 1", "parquet": "r.rec"}[src.kind]
    line += " + coalesce(e.n, 0)" if src.empty_lines else ""
    empty_join = "asof left join _empty e on r.rec > e.records_before" if src.empty_lines else ""
    second = _second_occurrence_sql(con, wide, changes)
    utc = tsql.local_to_utc_sql("p.naive", second, base, changes)
    parsed, si = _values_sql(cells, wide)
    nothing = " and ".join(f"e{c.i}" for c in cells) if wide else "e0"
    keep = ["rec", "line", "ts_utc"] + ([] if wide else ["point", "role"])
    keep += [f"s{c.i}" for c in cells] if wide else ["s0"]
    return f"""
        with p as (
            select r.rec, {line} as line, r.naive, r.utc_off, {parsed}
            from _rec r {empty_join}
        ),
        t as (
            select p.*, coalesce(p.utc_off, {utc}) as ts_utc, {si}
            from p
        )
        select {", ".join(keep)}, {nothing} as nothing,
               {_record_reasons_sql(src, cells, wide, changes, now)} as r0
        from t
    """


def _staged_sql(site: SiteConfig, cells: list[Cell], wide: bool) -> str:
    """_staged: the reason of every record (NULL: kept), and for the records left after the
    checks, the next one in time (`n`, per point in long files) and whether another has the
    same instant (`dup`, settled by _duplicates_sql)."""
    keep = ["rec", "line", "ts_utc"] + ([] if wide else ["point", "role"])
    keep += [f"s{c.i}" for c in cells] if wide else ["s0"]
    by = "" if wide else "point, "
    return f"""
        create or replace temp table _staged as
        with span as ({_span_sql()}),
        c as (
            select {", ".join("c." + k for k in keep)}, {_late_reasons_sql(site)} as reason
            from _checked c, span
        )
        select {", ".join(keep)}, reason, null::varchar as conflict_with,
               case when reason is null then lead(ts_utc) over w end as n,
               reason is null and (ts_utc = lag(ts_utc) over w or ts_utc = lead(ts_utc) over w)
                   as dup
        from c
        window w as (partition by {by}reason is null order by ts_utc, rec)
    """


def _span_sql() -> str:
    """The bulk of the file's samples: quartiles of the instants of the records kept so far."""
    return """
            select q[1] as q1, q[2] as q3, n
            from (select quantile_cont(ts_utc, [0.25, 0.75]) as q, count(*) as n
                  from _checked where r0 is null)
    """


def _next_sql(column: str, wide: bool, where: str = "true") -> str:
    """Set `column` of the kept records (and `where`) to the instant of the next such record
    (per point in long files): raw_trends.next_ts, so the resampling needs no sort of its own."""
    by = "" if wide else "partition by point "
    return f"""
        update _staged set {column} = x.n
        from (select rec, lead(ts_utc) over ({by}order by ts_utc, rec) as n
              from _staged where reason is null and {where}) as x
        where _staged.rec = x.rec
    """


def _values_sql(cells: list[Cell], wide: bool) -> tuple[str, str]:
    """(parsed: v = the number as logged, e = nothing logged; si: s = the SI value) per cell.
    A long record has one cell, whose unit follows from its point."""
    if wide:
        parsed = ", ".join(
            f"r.v{c.i} as v{c.i}, {_empty_sql(f'r.v{c.i}', f'r.x{c.i}')} as e{c.i}" for c in cells
        )
        return parsed, ", ".join(f"{si_sql(f'v{c.i}', c.unit)} as s{c.i}" for c in cells)
    role = " ".join(f"when {sql_str(c.point)} then {sql_str(c.role)}" for c in cells)
    si = " ".join(f"when {sql_str(c.point)} then {si_sql('v0', c.unit)}" for c in cells)
    parsed = (
        f"r.point, case r.point {role} end as role, r.v as v0, {_empty_sql('r.v', 'r.x')} as e0"
    )
    return parsed, f"case point {si} end as s0"


def _empty_sql(number: str, text: str) -> str:
    """SQL: the cell holds nothing (NULL or blanks); the text of a number is not looked at."""
    return f"({number} is null and coalesce(trim({text}), '') = '')"


def _cell_reason(i: int, lo: str, hi: str) -> str:
    return (
        f"case when v{i} is null and not e{i} then 'unparseable_value' "
        f"when not isfinite(v{i}) then 'non_finite_value' "
        f"when s{i} < {lo} or s{i} > {hi} then 'out_of_range' end"
    )


def _record_reasons_sql(
    src: Source, cells: list[Cell], wide: bool, changes: list[tsql.Transition], now: dt.datetime
) -> str:
    skipped = tsql.in_windows_sql("naive", changes, skipped=True)
    parts = []
    if src.truncated:
        parts.append("case when rec = (select max(rec) from _rec) then 'truncated_line' end")
    parts.append(
        "case when ts_utc is null then case when "
        f"{skipped} then 'nonexistent_local_time' else 'unparseable_timestamp' end end"
    )
    if wide:
        parts += [_cell_reason(c.i, repr(c.lo), repr(c.hi)) for c in cells]
    else:
        lo = " ".join(f"when {sql_str(c.point)} then {c.lo!r}" for c in cells)
        hi = " ".join(f"when {sql_str(c.point)} then {c.hi!r}" for c in cells)
        parts.append("case when role is null then 'unmapped_point' end")
        parts.append(_cell_reason(0, f"(case point {lo} end)", f"(case point {hi} end)"))
    future = (now + FUTURE_TOLERANCE).isoformat()
    parts.append(f"case when ts_utc > timestamptz '{future}' then 'timestamp_in_future' end")
    return "coalesce(" + ", ".join(parts) + ")"


def _late_reasons_sql(site: SiteConfig) -> str:
    """Reasons that need the whole file (its span: q1, q3, n of _span_sql) or come after every
    other check."""
    reach = _reach_sql("q1", "q3")
    floor = site.trends.min_timestamp_utc.isoformat()
    return f"""coalesce(r0,
        case when n > {SPAN_MIN_RECORDS} and (ts_utc < q1 - {reach} or ts_utc > q3 + {reach})
             then 'timestamp_outside_file_span' end,
        case when ts_utc < timestamptz '{floor}' then 'timestamp_implausible' end,
        case when nothing then 'missing_value' end)"""


def _reach_sql(q1: str, q3: str) -> str:
    """SQL: how far outside the quartiles of the file's instants a record may lie."""
    return f"(({q3} - {q1}) * 2 + interval {SPAN_TOLERANCE_DAYS} day)"


def _duplicates_sql(cells: list[Cell], wide: bool) -> str:
    """The same instant (and point) twice: identical repeats after the first are `duplicate`;
    differing readings are all `duplicate_conflict`, naming the other lines (we cannot know
    which one is true)."""
    key = ["ts_utc"] if wide else ["point", "ts_utc"]
    sig = "[" + ", ".join(f"round(s{c.i}, 9)" for c in cells) + "]" if wide else "round(s0, 9)"
    keys = ", ".join(key)
    return f"""
        update _staged set reason = d.reason, conflict_with = d.conflict_with
        from (
            with groups as (
                select {keys}, count(distinct {sig}) as nd,
                       string_agg(line::varchar, ', ' order by line) as lines
                from _staged where dup group by all
            )
            select s.rec,
                   case when g.nd > 1 then 'duplicate_conflict'
                        when row_number() over (
                            partition by {", ".join("s." + k for k in key)} order by s.rec) > 1
                        then 'duplicate' end as reason,
                   case when g.nd > 1 then 'lines ' || g.lines end as conflict_with
            from _staged s join groups g using ({keys}) where s.dup
        ) as d
        where _staged.rec = d.rec and d.reason is not null
    """


# ---- what goes where -------------------------------------------------------------------------


RAW_LONG_COLUMNS = "site, ingest_seq, line, role, ts_utc, value, next_ts"


def _record_cells(staged: Staged) -> list[Cell]:
    """A wide file's cells that every kept record has a value for (raw_records; the sparse
    ones go to raw_long)."""
    return [] if staged.shape == "long" else [c for c in staged.cells if c.i not in staged.sparse]


def record_roles(staged: Staged) -> list[str]:
    return [c.role for c in _record_cells(staged)]


def records_sql(staged: Staged, site: str, seq: int) -> str | None:
    """raw_records rows of a wide file's kept records (by name): site, ingest_seq, line,
    ts_utc, next_ts (the next kept record's instant; NULL: the file's last) and a column per
    role of the cells every kept record has a value for. None: no such cell."""
    full = _record_cells(staged)
    if not full:
        return None
    values = ", ".join(f"s.s{c.i} as {c.role}" for c in full)
    head = f"select {sql_str(site)} as site, {seq}::bigint as ingest_seq, s.line, s.ts_utc"
    if staged.in_order:  # the next kept record in the file (joins: on every thread)
        return f"{head}, s.next_ts, {values} from ({_with_next_sql('_skip')}) as s"
    return f"{head}, s.n as next_ts, {values} from _staged as s where s.reason is null"


def long_samples_sql(staged: Staged, site: str, seq: int) -> str | None:
    """raw_long rows (RAW_LONG_COLUMNS): every kept sample of a long file; of a wide file,
    those of its sparse cells, each with the next reading of its own role (NULL: its last)."""
    head = f"select {sql_str(site)}, {seq}::bigint, line"
    if staged.shape == "long":
        return f"{head}, role, ts_utc, s0, n from _staged where reason is null and s0 is not null"
    sparse = [c for c in staged.cells if c.i in staged.sparse]
    if staged.in_order:  # the next kept record with a value in the cell (_skip{i})
        parts = [
            f"{head}, {sql_str(c.role)}, ts_utc, s{c.i}, next_ts "
            f"from ({_with_next_sql(f'_skip{c.i}', c.i)})"
            for c in sparse
        ]
    else:
        parts = [
            f"{head}, {sql_str(c.role)}, ts_utc, s{c.i}, n{c.i} "
            f"from _staged where reason is null and s{c.i} is not null"
            for c in sparse
        ]
    return " union all ".join(parts) or None


def samples_with_points_sql(staged: Staged) -> str:
    """The kept samples as line, point, role, ts_utc, value (for reading a file on its own)."""
    if staged.shape == "long":
        return "select line, point, role, ts_utc, s0 as value from _staged where reason is null and s0 is not null"
    return " union all ".join(
        f"select line, {sql_str(c.point)} as point, {sql_str(c.role)} as role, ts_utc, s{c.i} as value "
        f"from _staged where reason is null and s{c.i} is not null"
        for c in staged.cells
    )


def quarantine_sql(staged: Staged, site: str, source_path: str) -> str:
    """quarantine rows: site, sha256, source_path, line, point, raw_timestamp, raw_value,
    reason, conflict_with. A wide line is one record: every mapped cell in raw_value."""
    head = (
        f"select {sql_str(site)}, {sql_str(staged.source.sha256)}, {sql_str(source_path)}, s.line"
    )
    if staged.shape == "long":
        point, value = "coalesce(r.point, '')", "coalesce(r.x, '')"
    else:
        point = "'*'"
        value = (
            "concat_ws('; ', "
            + ", ".join(f"{sql_str(c.point + '=')} || coalesce(r.x{c.i}, '')" for c in staged.cells)
            + ")"
        )
    if not staged.rows_quarantined:
        return f"{head}, '', '', '', s.reason, s.conflict_with from _staged s where false"
    return (
        f"{head}, {point}, coalesce(r.raw_ts, ''), {value}, s.reason, s.conflict_with "
        f"from _staged s join {staged.texts} r using (rec) where s.reason is not null "
        "order by s.line"
    )

"""One conflict policy across files: the same instant and point read with different values by
two files is settled here, in SQL, after the files' kept samples are in raw_trends.

`[trends] on_conflict` of the site file:
  "quarantine" (default): neither reading is trusted; both records go to quarantine as
      duplicate_conflict, each naming the other file and line;
  "newest_file": the reading of the file modified last (then: ingested last) stands; the other
      records go to quarantine as `superseded`, naming the file that won.
Within a file the same rule already applied at staging (stage.py: duplicate_conflict).
Identical readings of one instant in two files (overlapping exports) are no conflict: both stay,
and they agree.

A record (a wide line, a long row) is moved whole, as staging would have quarantined it. Its
raw_value is rebuilt from the stored reading in the logged unit and raw_timestamp is the
instant in UTC (the raw text itself is in the archived file, at the line given).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pipeline.site.config import SiteConfig
from pipeline.site.units import SI_AFFINE
from pipeline.trends.timestamps import sql_str
from pipeline.trends.warehouse import delete_samples, set_next_ts


@dataclass
class Conflicts:
    policy: str
    readings: int = 0  # conflicting readings across files (pairs)
    between: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"on_conflict": self.policy, "readings": self.readings, "between": self.between}


def settle(con: Any, site: SiteConfig, new_seqs: list[int]) -> Conflicts:
    """Find readings of the files `new_seqs` that conflict with another file's; quarantine the
    losing records by the site's policy."""
    name, policy = site.site.name, site.trends.on_conflict
    out = Conflicts(policy)
    files = con.execute(
        "select count(distinct ingest_seq) from raw_trends where site = ?", [name]
    ).fetchone()[0]
    if files < 2 or not new_seqs:
        return out
    _pairs(con, name, new_seqs)
    n = int(con.execute("select count(*) from _pairs").fetchone()[0])
    if n:
        out.readings = n
        _losers(con, policy)
        out.between = _between(con, policy)
        _move_losers(con, site)
    con.execute("drop table if exists _pairs; drop table if exists _losers")
    return out


def _pairs(con: Any, name: str, new_seqs: list[int]) -> None:
    """Conflicting readings: one side from a new file, the other from any other file (each pair
    once), restricted to the new files' span so the join stays small."""
    seqs = ", ".join(str(int(s)) for s in new_seqs)
    con.execute(
        f"""
        create or replace temp table _pairs as
        with n as (select * from raw_trends where site = ? and ingest_seq in ({seqs})),
        span as (select min(ts_utc) as t0, max(ts_utc) as t1 from n)
        select n.ingest_seq as seq_a, n.line as line_a, o.ingest_seq as seq_b, o.line as line_b
        from n
        join raw_trends o
          on o.site = n.site and o.role = n.role and o.ts_utc = n.ts_utc
         and o.ingest_seq <> n.ingest_seq
        , span
        where o.ts_utc between span.t0 and span.t1
          and (o.ingest_seq not in ({seqs}) or o.ingest_seq < n.ingest_seq)
          and round(n.value, 9) <> round(o.value, 9)
        """,
        [name],
    )


def _losers(con: Any, policy: str) -> None:
    """_losers(seq, line, reason, conflict_with): the records that leave raw_trends."""
    both = """
        select seq_a as seq, line_a as line, seq_b as other_seq, line_b as other_line from _pairs
        union all
        select seq_b, line_b, seq_a, line_a from _pairs
    """
    if policy == "newest_file":
        # the record loses where the other file is newer (modified later, then ingested later)
        where = """(fo.file_mtime, fo.ingest_seq) > (f.file_mtime, f.ingest_seq)"""
        reason = "'superseded'"
    else:
        where, reason = "true", "'duplicate_conflict'"
    con.execute(
        f"""
        create or replace temp table _losers as
        select b.seq, b.line, {reason} as reason,
               -- in one order, whatever the order the join gives the pairs in
               string_agg(distinct fo.source_path || ' line ' || b.other_line, '; '
                          order by fo.source_path || ' line ' || b.other_line) as conflict_with
        from ({both}) b
        join raw_files f on f.ingest_seq = b.seq
        join raw_files fo on fo.ingest_seq = b.other_seq
        where {where}
        group by b.seq, b.line
        """
    )


def _between(con: Any, policy: str) -> list[dict[str, Any]]:
    rows = con.execute(
        """
        select fa.source_path, fb.source_path, count(*),
               case when ? = 'newest_file' then
                    case when (fa.file_mtime, fa.ingest_seq) > (fb.file_mtime, fb.ingest_seq)
                         then fa.source_path else fb.source_path end end
        from _pairs p
        join raw_files fa on fa.ingest_seq = p.seq_a
        join raw_files fb on fb.ingest_seq = p.seq_b
        group by all order by 3 desc
        """,
        [policy],
    ).fetchall()
    return [{"files": [a, b], "readings": int(n), "kept": kept} for a, b, n, kept in rows]


def _logged_sql(site: SiteConfig) -> str:
    """SQL: a stored SI reading back in the unit it was logged in (inverse of si_sql)."""
    arms = []
    for role, spec in site.points.items():
        add, mul = SI_AFFINE[spec.unit]
        arms.append(f"when {sql_str(role)} then r.value / {mul!r} - {add!r}")
    return f"printf('%.10g', case r.role {' '.join(arms)} end)"


def _move_losers(con: Any, site: SiteConfig) -> None:
    con.execute(
        f"""
        insert into quarantine by name
        select r.site, f.sha256, f.source_path, r.line,
               case when f.shape = 'wide' then '*' else any_value(p.point) end as point,
               strftime(timezone('UTC', any_value(r.ts_utc)), '%Y-%m-%dT%H:%M:%SZ') as raw_timestamp,
               string_agg(p.point || '=' || {_logged_sql(site)}, '; ' order by p.point)
                   as raw_value,
               l.reason, l.conflict_with
        from raw_trends r
        join _losers l on l.seq = r.ingest_seq and l.line = r.line
        join raw_files f on f.ingest_seq = r.ingest_seq
        join site_points p on p.site = r.site and p.role = r.role
        where r.site = ?
        group by r.site, f.sha256, f.source_path, f.shape, r.line, l.reason, l.conflict_with
        """,
        [site.site.name],
    )
    delete_samples(
        con,
        "site = ? and (ingest_seq, line) in (select (seq, line) from _losers)",
        [site.site.name],
    )
    # a file that lost records: each remaining sample's next one in that file again
    set_next_ts(
        con, "site = ? and ingest_seq in (select distinct seq from _losers)", [site.site.name]
    )

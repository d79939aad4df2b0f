-- materialized: view
-- Staging: kept samples of every site in SI units, with the role's sample kind and limits.
-- A view: raw_trends already holds one reading per (site, role, instant), or identical
-- repeats of it (overlapping exports that agree); conflicting readings were settled at ingest
-- (pipeline/trends/conflicts.py), so there is nothing left to choose here.
-- `series` numbers each (site, role) for the integer sort key of trends_resampled;
-- `ingest_seq` is the file, `next_ts` the role's next sample in that file (NULL: its last),
-- `stored_in` the table behind raw_trends that holds it (raw_long or raw_records).
select
    s.site,
    s.role,
    p.series,
    p.kind,
    p.max_hold_s,
    p.max_fill_s,
    s.ingest_seq,
    s.ts_utc,
    s.next_ts,
    s.value,
    s.stored_in
from {{ ref('raw_trends') }} as s
join (
    select *, row_number() over (order by site, role) as series from {{ ref('site_points') }}
) as p using (site, role)

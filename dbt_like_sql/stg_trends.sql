-- Staging: kept samples of every site in SI units, one value per (site, role, instant).
-- The same instant may arrive in two exports (overlapping downloads): the file ingested
-- last wins, since a re-export is usually the corrected one.
select
    s.site,
    s.role,
    p.kind,
    p.max_hold_s,
    p.max_fill_s,
    s.ts_utc,
    s.value
from {{ ref('raw_trends') }} as s
join {{ ref('site_points') }} as p using (site, role)
qualify row_number() over (
    partition by s.site, s.role, s.ts_utc order by s.ingest_seq desc, s.line desc
) = 1

-- Each sample holds its value until the next sample of the same point, but never longer
-- than the point's max_hold_s (beyond that we do not know the value: a gap); the last
-- sample holds to the end of the site's data. Each held
-- interval is cut into 15-minute bins:
--   analog points: time-weighted mean of the held values over the bin;
--   cov points (counts, states): sample-and-hold, the value in force at the bin's start
--   (or the first one inside the bin when nothing held at its start).
with held as (
    select
        site, role, kind, max_fill_s, ts_utc as t0, value,
        least(
            coalesce(lead(ts_utc) over (partition by site, role order by ts_utc),
                     -- a point's last sample holds to the end of the site's data
                     greatest(max(ts_utc) over (partition by site) + interval {{ var('step_minutes') }} minute,
                              ts_utc + interval {{ var('step_minutes') }} minute)),
            ts_utc + to_seconds(max_hold_s)
        ) as t1
    from {{ ref('stg_trends') }}
),
pieces as (
    select
        h.*,
        bin,
        extract(epoch from least(h.t1, bin + interval {{ var('step_minutes') }} minute) - greatest(h.t0, bin)) as overlap_s
    from held as h,
        unnest(range(time_bucket(interval {{ var('step_minutes') }} minute, h.t0), h.t1, interval {{ var('step_minutes') }} minute)) as b(bin)
)
select
    site,
    role,
    any_value(kind) as kind,
    any_value(max_fill_s) as max_fill_s,
    bin as ts_utc,
    case when any_value(kind) = 'cov' then arg_min(value, t0)
         else sum(value * overlap_s) / sum(overlap_s) end as value,
    sum(overlap_s) / {{ var('step_seconds') }}.0 as coverage
from pieces
where overlap_s > 0
group by site, role, bin

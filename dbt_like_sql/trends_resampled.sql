-- Each sample holds its value until the next sample of the same point, but never longer
-- than the point's max_hold_s (beyond that we do not know the value: a gap); the last
-- sample holds to the end of the site's data. Each held interval is cut into 15-minute bins:
--   analog points: time-weighted mean of the held values over the bin;
--   cov points (counts, states): sample-and-hold, the value in force at the bin's start
--   (or the first one inside the bin when nothing held at its start).
-- Times are integer milliseconds and the next sample is found by one sort on a single
-- integer key, series * 2^52 + (ms + 2^50), which is several times faster than a window
-- partitioned by strings. An identical repeat of an instant holds for zero time.
with series as (
    select
        series,
        any_value(site) as site,
        any_value(role) as role,
        any_value(kind) as kind,
        any_value(max_hold_s) * 1000 as max_hold_ms,
        any_value(max_fill_s) as max_fill_s,
        max(epoch_ms(ts_utc)) as t_last
    from {{ ref('stg_trends') }}
    group by series
),
ends as (
    select site, max(t_last) + {{ var('step_ms') }} as t_end from series group by site
),
holds as (
    select s.series, s.max_hold_ms, e.t_end from series as s join ends as e using (site)
),
keyed as (
    select series * 4503599627370496 + epoch_ms(ts_utc) + 1125899906842624 as k, value
    from {{ ref('stg_trends') }}
),
samples as (
    select
        k // 4503599627370496 as series,
        k % 4503599627370496 - 1125899906842624 as t0,
        value,
        case when k_next // 4503599627370496 = k // 4503599627370496
             then k_next % 4503599627370496 - 1125899906842624 end as t_next
    from (select k, value, lead(k) over (order by k) as k_next from keyed)
),
held as materialized (
    select
        s.series,
        s.t0,
        s.value,
        least(coalesce(s.t_next, greatest(h.t_end, s.t0 + {{ var('step_ms') }})),
              s.t0 + h.max_hold_ms) as t1,
        s.t0 - ((s.t0 % {{ var('step_ms') }}) + {{ var('step_ms') }}) % {{ var('step_ms') }} as bin0
    from samples as s
    join holds as h using (series)
),
pieces as (
    -- most samples of a fast log end inside their own bin: one piece, no range to unnest
    select series, bin0 as bin, t0, value, t1 - t0 as overlap_ms
    from held
    where t1 <= bin0 + {{ var('step_ms') }}
    union all
    select series, bin, t0, value,
           least(t1, bin + {{ var('step_ms') }}) - greatest(t0, bin) as overlap_ms
    from held, unnest(range(bin0, t1, {{ var('step_ms') }})) as b(bin)
    where t1 > bin0 + {{ var('step_ms') }}
),
binned as (
    select
        series,
        bin,
        arg_min(value, t0) as first_held,
        sum(value * overlap_ms) / sum(overlap_ms) as mean,
        sum(overlap_ms) / {{ var('step_ms') }}.0 as coverage
    from pieces
    where overlap_ms > 0
    group by series, bin
)
select
    a.site,
    a.role,
    a.kind,
    a.max_fill_s,
    make_timestamptz(b.bin * 1000) as ts_utc,
    case when a.kind = 'cov' then b.first_held else b.mean end as value,
    b.coverage
from binned as b
join series as a using (series)

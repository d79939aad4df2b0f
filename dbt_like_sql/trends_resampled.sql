-- Each sample holds its value until the next sample of the same point, but never longer
-- than the point's max_hold_s (beyond that we do not know the value: a gap); the last
-- sample holds to the end of the site's data. Each held interval is cut into 15-minute bins:
--   analog points: time-weighted mean of the held values over the bin;
--   cov points (counts, states): sample-and-hold, the value in force at the bin's start
--   (or the first one inside the bin when nothing held at its start).
-- Times are integer milliseconds. The next sample of a point:
--   - in a file whose span (for that point) overlaps no other file's, it is the file's own
--     next sample (next_ts, found at ingest), and after the file's last sample the first
--     sample of the next file: no sort of every sample here;
--   - where files overlap (repeats, corrections), one sort of those samples on a single
--     integer key, series * 2^52 + (ms + 2^50). An identical repeat of an instant holds for
--     zero time.
-- Exact and order-independent: the time-weighted sums are DECIMAL (integer arithmetic), so
-- the table is bit for bit the same on any number of threads.
with files as (
    select
        series,
        ingest_seq,
        any_value(site) as site,
        any_value(role) as role,
        any_value(kind) as kind,
        any_value(max_hold_s) * 1000 as max_hold_ms,
        any_value(max_fill_s) as max_fill_s,
        epoch_ms(min(ts_utc)) as f0,  -- epoch_ms is monotonic: the same as min(epoch_ms(..))
        epoch_ms(max(ts_utc)) as f1
    from {{ ref('stg_trends') }}
    group by series, ingest_seq
),
series as (
    select
        series,
        any_value(site) as site,
        any_value(role) as role,
        any_value(kind) as kind,
        any_value(max_hold_ms) as max_hold_ms,
        any_value(max_fill_s) as max_fill_s,
        max(f1) as t_last
    from files
    group by series
),
ends as (
    select site, max(t_last) + {{ var('step_ms') }} as t_end from series group by site
),
holds as (
    select s.series, s.max_hold_ms, e.t_end from series as s join ends as e using (site)
),
-- files of a point whose spans overlap (sharing an instant counts) form one cluster
opened as (
    select
        series,
        ingest_seq,
        f0,
        coalesce(f0 > max(f1) over (partition by series order by f0, ingest_seq
                                    rows between unbounded preceding and 1 preceding),
                 true) as opens
    from files
),
numbered as (
    select
        *,
        sum(opens::int) over (partition by series order by f0, ingest_seq
                              rows between unbounded preceding and current row) as cluster
    from opened
),
clusters as (
    select
        series,
        cluster,
        count(*) as n_files,
        lead(min(f0)) over (partition by series order by cluster) as next_start
    from numbered
    group by series, cluster
),
-- per file of a point: its cluster, and the point's hold limit and the site's end
file_clusters as (
    select n.series, n.ingest_seq, c.n_files, c.next_start, h.max_hold_ms, h.t_end
    from numbered as n
    join clusters as c using (series, cluster)
    join holds as h using (series)
),
alone as (
    select
        s.series,
        epoch_ms(s.ts_utc) as t0,
        s.value,
        coalesce(epoch_ms(s.next_ts), f.next_start) as t_next,
        f.max_hold_ms,
        f.t_end
    from {{ ref('stg_trends') }} as s
    join file_clusters as f using (series, ingest_seq)
    where f.n_files = 1
),
keyed as (
    select
        s.series * 4503599627370496 + epoch_ms(s.ts_utc) + 1125899906842624 as k,
        s.value,
        f.next_start,
        f.max_hold_ms,
        f.t_end
    from {{ ref('stg_trends') }} as s
    join file_clusters as f using (series, ingest_seq)
    where f.n_files > 1
),
overlapping as (
    select
        k // 4503599627370496 as series,
        k % 4503599627370496 - 1125899906842624 as t0,
        value,
        case when k_next // 4503599627370496 = k // 4503599627370496
             then least(k_next % 4503599627370496 - 1125899906842624, next_start)
             else next_start end as t_next,
        max_hold_ms,
        t_end
    from (select *, lead(k) over (order by k) as k_next from keyed)
),
held as (
    select
        s.series,
        s.t0,
        s.value,
        least(coalesce(s.t_next, greatest(s.t_end, s.t0 + {{ var('step_ms') }})),
              s.t0 + s.max_hold_ms) as t1,
        s.t0 - ((s.t0 % {{ var('step_ms') }}) + {{ var('step_ms') }}) % {{ var('step_ms') }} as bin0
    from (select * from alone union all select * from overlapping) as s
),
-- the part of each hold inside its own bin; holds of a point do not overlap, so at most
-- the bin's last hold reaches into later bins (carried below)
own as (
    select
        series,
        bin0 as bin,
        arg_min(value, t0) as first_held,
        sum((value * (least(t1, bin0 + {{ var('step_ms') }}) - t0))::decimal(38, 10)) as vt,
        sum(least(t1, bin0 + {{ var('step_ms') }}) - t0) as dt,
        max(t1) as t1_last,
        arg_max(value, t1) as v_last
    from held
    where t1 > t0
    group by series, bin0
),
carried as (
    select series, bin, v_last as value, least(t1_last, bin + {{ var('step_ms') }}) - bin as dt
    from (
        select series, v_last, t1_last,
               unnest(range(bin + {{ var('step_ms') }}, t1_last, {{ var('step_ms') }})) as bin
        from own
        where t1_last > bin + {{ var('step_ms') }}
    )
),
binned as (
    select
        coalesce(o.series, c.series) as series,
        coalesce(o.bin, c.bin) as bin,
        coalesce(c.value, o.first_held) as first_held,
        (coalesce(o.vt, 0) + coalesce((c.value * c.dt)::decimal(38, 10), 0))::double
            / (coalesce(o.dt, 0) + coalesce(c.dt, 0)) as mean,
        (coalesce(o.dt, 0) + coalesce(c.dt, 0)) / {{ var('step_ms') }}.0 as coverage
    from own as o
    full join carried as c on o.series = c.series and o.bin = c.bin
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

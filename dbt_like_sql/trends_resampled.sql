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
-- A wide file's records (raw_records, a value column per role) are binned as records: a
-- record whose next one follows within every point's hold limit holds all its values until
-- then, so its roles share the interval and one aggregation per (file, bin) serves them all
-- ("interior"). Its other records (the file's last, those before a long gap) are binned one
-- sample at a time like everything else. The per-bin sums of both parts add up.
-- Exact and order-independent: the time-weighted sums are DECIMAL (integer arithmetic), so
-- the table is bit for bit the same on any number of threads and whichever part binned it.
with points as (
    -- the same numbering as stg_trends' series
    select site, role, kind, max_hold_s * 1000 as max_hold_ms, max_fill_s,
           row_number() over (order by site, role) as series
    from {{ ref('site_points') }}
),
-- a wide file's records: the roles each file has and its span (raw_records holds only the
-- cells that every record of its file has, so a role's span is the file's)
record_spans as (
    unpivot (
        select site, ingest_seq,
               epoch_ms(min(ts_utc)) as f0,
               epoch_ms(max(ts_utc)) as f1,
               count(columns(* exclude (site, ingest_seq, line, ts_utc, next_ts)))
        from {{ ref('raw_records') }}
        group by site, ingest_seq
    ) on columns(* exclude (site, ingest_seq, f0, f1)) into name role value n
),
files as (
    select p.series, r.ingest_seq, p.site, p.role, p.kind, p.max_hold_ms, p.max_fill_s,
           r.f0, r.f1, true as wide
    from record_spans as r
    join points as p using (site, role)
    where r.n > 0
    union all
    select
        series,
        ingest_seq,
        any_value(site),
        any_value(role),
        any_value(kind),
        any_value(max_hold_s) * 1000,
        any_value(max_fill_s),
        epoch_ms(min(ts_utc)),  -- epoch_ms is monotonic: the same as min(epoch_ms(..))
        epoch_ms(max(ts_utc)),
        false
    from {{ ref('stg_trends') }}
    where stored_in = 'raw_long'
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
    select n.series, n.ingest_seq, f.site, f.role, f.wide, c.n_files, c.next_start,
           h.max_hold_ms, h.t_end
    from numbered as n
    join clusters as c using (series, cluster)
    join holds as h using (series)
    join files as f using (series, ingest_seq)
),
-- wide files with a role that overlaps no other file (ingest_seq numbers files across sites)
wide_alone as (
    select distinct ingest_seq from file_clusters where wide and n_files = 1
),
records as not materialized (
    select
        r.* exclude (site, ingest_seq, line, ts_utc, next_ts),
        r.site,
        r.ingest_seq,
        epoch_ms(r.ts_utc) as t0,
        epoch_ms(r.next_ts) as t_next,
        -- within the shortest hold limit of any point: every role holds until the next record
        coalesce(epoch_ms(r.next_ts) - epoch_ms(r.ts_utc) between 1 and h.hold_ms, false)
            as interior
    from {{ ref('raw_records') }} as r
    semi join wide_alone as w using (ingest_seq)
    cross join (select min(max_hold_ms) as hold_ms from points) as h
),
-- interior records, binned once per (file, bin) for every role: a struct per role column
interior_bins as (
    select
        site,
        ingest_seq,
        bin0 as bin,
        min(t0) as t0_first,
        sum(least(t_next, bin0 + {{ var('step_ms') }}) - t0) as dt,
        max(t_next) as t1_last,
        struct_pack(
            first_held := arg_min(columns(* exclude (site, ingest_seq, t0, t_next, interior, bin0)), t0),
            vt := sum((columns(* exclude (site, ingest_seq, t0, t_next, interior, bin0))
                       * (least(t_next, bin0 + {{ var('step_ms') }}) - t0))::decimal(38, 10)),
            v_last := arg_max(columns(* exclude (site, ingest_seq, t0, t_next, interior, bin0)), t_next))
    from (
        select *,
               t0 - ((t0 % {{ var('step_ms') }}) + {{ var('step_ms') }}) % {{ var('step_ms') }} as bin0
        from records
        where interior
    )
    group by site, ingest_seq, bin0
),
interior_own as (
    select f.series, b.bin, b.t0_first, b.part.first_held as first_held, b.part.vt as vt,
           b.dt, b.t1_last, b.part.v_last as v_last
    from (
        unpivot interior_bins
        on columns(* exclude (site, ingest_seq, bin, t0_first, dt, t1_last))
        into name role value part
    ) as b
    join file_clusters as f using (site, ingest_seq, role)
    where f.n_files = 1 and b.part.vt is not null
),
-- the samples binned one at a time: wide records that are not interior, and raw_long's
edge_samples as (
    unpivot (
        select * exclude (interior) from records where not interior
    )
    on columns(* exclude (site, ingest_seq, t0, t_next))
    into name role value value
),
alone as (
    select
        f.series,
        s.t0,
        s.value,
        coalesce(s.t_next, f.next_start) as t_next,
        f.max_hold_ms,
        f.t_end
    from edge_samples as s
    join file_clusters as f using (site, ingest_seq, role)
    where f.n_files = 1
    union all
    select
        s.series,
        epoch_ms(s.ts_utc) as t0,
        s.value,
        coalesce(epoch_ms(s.next_ts), f.next_start) as t_next,
        f.max_hold_ms,
        f.t_end
    from {{ ref('stg_trends') }} as s
    join file_clusters as f using (series, ingest_seq)
    where s.stored_in = 'raw_long' and f.n_files = 1 and not f.wide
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
sample_own as (
    select
        series,
        bin0 as bin,
        min(t0) as t0_first,
        arg_min(value, t0) as first_held,
        sum((value * (least(t1, bin0 + {{ var('step_ms') }}) - t0))::decimal(38, 10)) as vt,
        sum(least(t1, bin0 + {{ var('step_ms') }}) - t0) as dt,
        max(t1) as t1_last,
        arg_max(value, t1) as v_last
    from held
    where t1 > t0
    group by series, bin0
),
-- both parts of a bin together (DECIMAL and integer sums: exact in any grouping); a bin
-- has one part or both (a file's last record or a gap shares its bin with interior ones)
own as (
    select
        coalesce(i.series, s.series) as series,
        coalesce(i.bin, s.bin) as bin,
        case when s.t0_first is null or i.t0_first < s.t0_first
             then i.first_held else s.first_held end as first_held,
        coalesce(i.vt, 0) + coalesce(s.vt, 0) as vt,
        coalesce(i.dt, 0) + coalesce(s.dt, 0) as dt,
        greatest(i.t1_last, s.t1_last) as t1_last,
        case when s.t1_last is null or i.t1_last > s.t1_last
             then i.v_last else s.v_last end as v_last
    from interior_own as i
    full join sample_own as s on i.series = s.series and i.bin = s.bin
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

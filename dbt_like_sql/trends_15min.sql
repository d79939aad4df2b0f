-- The regular 15-minute grid per site, one column per role.
-- Missing bins are a gap; a gap no longer than the point's max_fill_s is filled (linear
-- interpolation for analog points, the last value for cov points) and flagged 1; a longer
-- gap, or one at either end of the data, is left NULL and flagged 2 so that no training
-- window crosses it. gap_flag of a row is the worst flag of its points.
with span as (
    select site, min(ts_utc) as t_first, max(ts_utc) as t_last
    from {{ ref('trends_resampled') }} group by site
),
roles as (
    select site, role, any_value(kind) as kind, any_value(max_fill_s) as max_fill_s,
           count(value) as n
    from {{ ref('trends_resampled') }} group by site, role
),
-- the points with a missing bin (trends_resampled's bins lie on the grid, one per point and
-- step): only these go on the grid and through the windows below, which find the measured
-- bins around each gap; a point measured in every bin needs neither
gappy as (
    select r.site, r.role, r.kind, r.max_fill_s
    from roles as r join span as s using (site)
    where r.n < (epoch_ms(s.t_last) - epoch_ms(s.t_first)) // ({{ var('step_seconds') }} * 1000) + 1
),
grid as (
    select r.site, r.role, r.kind, r.max_fill_s, g.ts_utc
    from gappy as r
    join span as s using (site),
        unnest(range(s.t_first, s.t_last + interval {{ var('step_minutes') }} minute, interval {{ var('step_minutes') }} minute)) as g(ts_utc)
),
bins as (
    select g.site, g.role, g.kind, g.max_fill_s, g.ts_utc, v.value
    from grid as g
    left join {{ ref('trends_resampled') }} as v using (site, role, ts_utc)
),
joined as (
    select
        b.*,
        last_value(case when b.value is not null then b.ts_utc end ignore nulls) over w_prev as t_prev,
        last_value(b.value ignore nulls) over w_prev as v_prev,
        first_value(case when b.value is not null then b.ts_utc end ignore nulls) over w_next as t_next,
        first_value(b.value ignore nulls) over w_next as v_next
    from bins as b
    window
        w_prev as (partition by b.site, b.role order by b.ts_utc
                   rows between unbounded preceding and current row),
        w_next as (partition by b.site, b.role order by b.ts_utc
                   rows between current row and unbounded following)
    union all
    select v.site, v.role, v.kind, v.max_fill_s, v.ts_utc, v.value,
           null::timestamptz, null::double, null::timestamptz, null::double
    from {{ ref('trends_resampled') }} as v
    anti join gappy as g using (site, role)
),
filled as (
    select
        site, role, ts_utc,
        case
            when value is not null then value
            when t_prev is null or t_next is null then null
            when extract(epoch from t_next - t_prev) - {{ var('step_seconds') }} > max_fill_s then null
            when kind = 'cov' then v_prev
            else v_prev + (v_next - v_prev)
                 * extract(epoch from ts_utc - t_prev) / extract(epoch from t_next - t_prev)
        end as value,
        case
            when value is not null then 0
            when t_prev is null or t_next is null then 2
            when extract(epoch from t_next - t_prev) - {{ var('step_seconds') }} > max_fill_s then 2
            else 1
        end as flag
    from joined
),
wide as (
    select
        site,
        ts_utc,
        max(value) filter (where role = 'zone_temp') as zone_temp_c,
        max(value) filter (where role = 'outdoor_temp') as outdoor_temp_c,
        max(value) filter (where role = 'solar') as solar_w_m2,
        max(value) filter (where role = 'occupancy') as occupancy,
        max(value) filter (where role = 'hvac_load') as hvac_load_logged_w,
        max(value) filter (where role = 'supply_airflow') as supply_airflow_m3s,
        max(value) filter (where role = 'outdoor_airflow') as outdoor_airflow_m3s,
        max(value) filter (where role = 'supply_temp') as supply_temp_c,
        max(value) filter (where role = 'mixed_temp') as mixed_temp_c,
        max(flag) as gap_flag
    from filled
    group by site, ts_utc
)
select
    * exclude (hvac_load_logged_w),
    -- DESIGN.md: where no load is logged it follows from the air side,
    -- u = rho c_p Q_sup (T_sup - T_zone), rho and c_p from pipeline/constants.py.
    coalesce(
        hvac_load_logged_w,
        {{ var('rho_air') }} * {{ var('cp_air') }} * supply_airflow_m3s * (supply_temp_c - zone_temp_c)
    ) as hvac_load_w
from wide
order by site, ts_utc

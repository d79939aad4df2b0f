"""Drift and retraining: model_residuals (asset), residual_drift_sensor and landing_sensor,
retrain_job (regime_windows and everything downstream), and the weekly retrain schedule.

The sensor reads only the metadata of model_residuals' latest materialisation (sensors have a
~60 s deadline, so the residuals are computed in the asset). Its cursor is JSON:
`{"storage_id": <last materialisation read>, "observed": [...], "requested": [...]}`, so a
re-evaluation or a restart never records or requests the same boundary twice.
"""

import datetime as dt
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import dagster as dg

from pipeline import paths
from pipeline.defs.handoff import clean_frame
from pipeline.defs.partitions import SITES
from pipeline.defs.site_resource import SiteResource
from pipeline.modnn.model_ref import ModelRef
from pipeline.modnn.windows import RegimeWindows
from pipeline.trends.clean_table import CleanTable

# what the metadata says while no streak has suggested a boundary (an empty cell reads as a bug)
NO_BOUNDARY = "none (no drift streak)"
NO_CHANGEPOINT = "none (too few days)"


@dg.asset(
    group_name="deploy",
    partitions_def=SITES,
    kinds={"pytorch"},
    description="The production PI-ModNN's one-day-ahead residuals from each local midnight of "
    "the clean data after its training span: daily MAE, its ratio to the model's validation "
    "MAE (same procedure on the validation days), the drift streak and a suggested boundary.",
)
def model_residuals(
    context: dg.AssetExecutionContext,
    site: SiteResource,
    clean_15min: CleanTable,
    regime_windows: RegimeWindows,
    pimodnn_model: ModelRef,
) -> dg.Output[dict[str, Any]]:
    import numpy as np

    from pipeline.deploy.drift import daily_mae, day_starts, residual_report
    from pipeline.modnn.io import load_bundle

    cfg = site.load(context.partition_key)
    clean = clean_frame(clean_15min)
    bundle = load_bundle(pimodnn_model.bundle_dir)
    tz, enc = cfg.site.timezone, bundle.config.encoder_len
    spans = regime_windows.spans
    val_days = day_starts(clean, spans.val.start_ts, tz, enc)
    val_days = val_days[val_days + bundle.config.decoder_len <= spans.val.stop]
    val_mae = (
        float(np.nanmean(daily_mae(bundle, clean, val_days))) if len(val_days) else float("nan")
    )
    after = day_starts(clean, spans.train.stop_ts, tz, enc)
    rep = residual_report(
        clean,
        after,
        daily_mae(bundle, clean, after),
        val_mae,
        cfg.drift.threshold_ratio,
        cfg.drift.days,
        tz,
        pimodnn_model.version,
    )
    context.log.info(
        f"{len(rep.daily)} days, last ratio {rep.last_ratio}, streak {rep.streak_days} "
        f"(needs {rep.days_required}), suggested boundary {rep.suggested_boundary}"
    )
    from pipeline import plots
    from pipeline.deploy.drift_view import residuals_png

    png = residuals_png(rep)
    return dg.Output(
        rep.to_dict(),
        metadata={
            "site": cfg.site.name,
            "residuals": dg.MetadataValue.md(plots.markdown_image(png, "daily residuals")),
            "val_mae_c": round(rep.val_mae_c, 3),
            "last_ratio": rep.last_ratio if rep.last_ratio is not None else -1.0,
            "streak_days": rep.streak_days,
            "suggested_boundary": rep.suggested_boundary or NO_BOUNDARY,
            # ruptures' one break of the daily MAE, shown beside the streak rule's boundary
            "changepoint_boundary": rep.extra.get("changepoint_boundary") or NO_CHANGEPOINT,
            "days_since_boundary": rep.days_since_boundary,
            # the drift sensor reads these three (the site's [drift] settings)
            "days_required": rep.days_required,
            "threshold_ratio": rep.threshold_ratio,
            "min_regime_days": cfg.drift.min_regime_days,
            "drift_rule": f"ratio > {rep.threshold_ratio:g} for {rep.days_required} day(s) in "
            f"a row; a retrain once {cfg.drift.min_regime_days} clean days of the new regime exist",
            "model_version": rep.model_version,
            "daily": dg.MetadataValue.json(rep.daily[-60:]),
        },
    )


retrain_job = dg.define_asset_job(
    "retrain_job",
    selection=dg.AssetSelection.assets("regime_windows").downstream(),
    executor_def=dg.in_process_executor,
    description="Retrain from regime_windows on: model, report, ensemble, agent, evaluation, "
    "bundle, residuals. Requested by the drift sensor and the weekly schedule.",
)

# The zone model alone ([drift] retrain = "model"): a site that runs no controller chain, or one
# whose operator wants the model first and the agent on demand.
model_retrain_job = dg.define_asset_job(
    "model_retrain_job",
    selection=dg.AssetSelection.assets(
        "regime_windows", "pimodnn_tuning", "pimodnn_model", "consistency_report", "model_residuals"
    ),
    executor_def=dg.in_process_executor,
    description="Retrain the zone model only: regime windows, tuning, fit, consistency report "
    "(production if it passes), fresh residuals. The drift sensor requests it for sites with "
    '[drift] retrain = "model".',
)
RETRAIN_JOBS = {"controller": retrain_job, "model": model_retrain_job}


def sensor_interval_s() -> int:
    """Seconds between a sensor's evaluations: THERMOPILOT_SENSOR_INTERVAL_S, default 60. The
    drift story sets 10 so that a day's batch takes seconds, not minutes; below 5 the daemon's
    own loop (5 s) is the limit anyway."""
    raw = os.environ.get("THERMOPILOT_SENSOR_INTERVAL_S", "60")
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"THERMOPILOT_SENSOR_INTERVAL_S={raw!r}: expected whole seconds") from None
    if not 5 <= value <= 86_400:
        raise ValueError(f"THERMOPILOT_SENSOR_INTERVAL_S={value}: expected 5 to 86400 seconds")
    return value


ingest_job = dg.define_asset_job(
    "ingest_job",
    selection=(dg.AssetSelection.groups("ingest") - dg.AssetSelection.assets("virtual_site_trends"))
    | dg.AssetSelection.assets("model_residuals"),
    executor_def=dg.in_process_executor,
    description="New files in the landing folder: ingest, clean, and fresh residuals.",
)


@dataclass(frozen=True)
class DriftTick:
    """What one evaluation of the drift sensor decided (pure: tested table by table)."""

    cursor: dict[str, Any]
    skip: str | None = None
    observe: str | None = None  # a boundary to record as an AssetObservation
    request: str | None = None  # a boundary to retrain from


def drift_tick(cursor: dict[str, Any], storage_id: int | None, md: dict[str, Any]) -> DriftTick:
    cur: dict[str, Any] = {"storage_id": None, "observed": [], "requested": []} | cursor
    if storage_id is None:
        return DriftTick(cur, skip="model_residuals has not been materialised yet")
    if cur["storage_id"] is not None and storage_id <= cur["storage_id"]:
        return DriftTick(cur, skip=f"no new residuals since materialisation {cur['storage_id']}")
    cur = cur | {"storage_id": storage_id}
    boundary = md.get("suggested_boundary") or None
    if boundary == NO_BOUNDARY:
        boundary = None
    if md["streak_days"] < md["days_required"] or boundary is None:
        return DriftTick(
            cur,
            skip=f"ratio above {md['threshold_ratio']} for {md['streak_days']} of "
            f"{md['days_required']} days: no drift",
        )
    if boundary in cur["requested"]:
        return DriftTick(cur, skip=f"retrain from {boundary} already requested")
    observe = None if boundary in cur["observed"] else boundary
    if observe:
        cur = cur | {"observed": [*cur["observed"], boundary]}
    if md["days_since_boundary"] < md["min_regime_days"]:
        return DriftTick(
            cur,
            skip=f"drift since {boundary}: the new regime holds "
            f"{md['days_since_boundary']:.1f} of {md['min_regime_days']} days needed",
            observe=observe,
        )
    return DriftTick(
        cur | {"requested": [*cur["requested"], boundary]}, observe=observe, request=boundary
    )


def retrain_run_config(boundary: str, days_since: float) -> dict[str, Any]:
    """Train on the new regime only: its days split about 60/20/20, with at least 3 days each for
    validation and test (a 2-day span can fall on one logger gap and hold no window)."""
    usable = max(int(days_since) - 1, 9)
    test = val = max(3, usable // 5)
    return {
        "ops": {
            "regime_windows": {
                "config": {
                    "train_days": usable - test - val,
                    "val_days": val,
                    "test_days": test,
                    "record_boundary": boundary,
                    "regime": f"drift_{boundary}",
                }
            }
        }
    }


def _latest(
    context: dg.SensorEvaluationContext, site: str, asset: str = "model_residuals"
) -> tuple[int | None, dict[str, Any]]:
    records = context.instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=dg.AssetKey(asset), asset_partitions=[site]),
        limit=1,
    ).records
    if not records:
        return None, {}
    mat = records[0].asset_materialization
    md = {k: v.value for k, v in (mat.metadata if mat else {}).items()}
    return int(records[0].storage_id), md


def site_cursors(text: str | None) -> dict[str, Any]:
    """A sensor cursor holds one entry per site: `{"<site>": <that site's cursor>}`."""
    return json.loads(text) if text else {}


def retrain_job_name(site: str, sites: SiteResource | None = None) -> str:
    """The job a drift retrain of `site` runs: its `[drift] retrain` (the whole chain, else the
    model alone). A site file that went away or does not load gets the whole chain, whose first
    step then fails with the file's own error."""
    try:
        choice = (sites or SiteResource()).load(site).drift.retrain
    except dg.Failure:
        choice = "controller"
    return RETRAIN_JOBS[choice].name


@dg.sensor(
    jobs=[retrain_job, model_retrain_job],
    minimum_interval_seconds=sensor_interval_s(),
    default_status=dg.DefaultSensorStatus.RUNNING,
)
def residual_drift_sensor(context: dg.SensorEvaluationContext) -> dg.SensorResult:
    """Each site on its own: its residuals, its cursor entry, a retrain run of its partition
    (`retrain_job`, or `model_retrain_job` where `[drift] retrain = "model"`)."""
    cursors = site_cursors(context.cursor)
    events: list[dg.AssetObservation] = []
    requests: list[dg.RunRequest] = []
    skips: list[str] = []
    for site in context.instance.get_dynamic_partitions(SITES.name or "sites"):
        storage_id, md = _latest(context, site)
        tick = drift_tick(cursors.get(site, {}), storage_id, md)
        cursors[site] = tick.cursor
        if tick.observe:
            events.append(
                dg.AssetObservation(
                    asset_key="model_residuals",
                    partition=site,
                    metadata={
                        "suggested_boundary": tick.observe,
                        "source": "residual_drift_sensor",
                    },
                )
            )
        if tick.request:
            requests.append(
                dg.RunRequest(
                    run_key=f"{site}:{tick.request}",
                    job_name=retrain_job_name(site),
                    partition_key=site,
                    run_config=retrain_run_config(tick.request, float(md["days_since_boundary"])),
                    tags={"thermopilot/boundary": tick.request, "thermopilot/site": site},
                )
            )
        elif tick.skip:
            skips.append(f"{site}: {tick.skip}")
    return dg.SensorResult(
        run_requests=requests,
        asset_events=events,
        cursor=json.dumps(cursors, sort_keys=True),
        skip_reason=("; ".join(skips) or "no site partitions yet") if not requests else None,
    )


def landing_state(folder: Path) -> dict[str, list[Any]]:
    """Names, sizes and hashes of the files waiting in a landing folder."""
    from pipeline.trends.clean_table import file_sha256

    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return {str(p.relative_to(folder)): [p.stat().st_size, file_sha256(p)] for p in files}  # type: ignore[misc]


def ingest_selection(has_model: bool) -> list[dg.AssetKey] | None:
    """What an ingest run materialises: all of ingest_job, or, before the site has a zone model,
    all but model_residuals (which would fail on the missing model)."""
    if has_model:
        return None
    from pipeline import sqlmodels
    from pipeline.defs.ingest import clean_15min, raw_trends

    sql = [dg.AssetKey(name) for name in sqlmodels.load_models()]
    return sorted([*raw_trends.keys, *sql, *clean_15min.keys], key=lambda k: k.to_user_string())


@dg.sensor(job=ingest_job, minimum_interval_seconds=sensor_interval_s())
def landing_sensor(context: dg.SensorEvaluationContext) -> dg.SensorResult:
    """New or changed files in a site's landing folder: an ingest run of that site only (with
    fresh residuals once the site has a zone model)."""
    cursors = site_cursors(context.cursor)
    requests = []
    for site in context.instance.get_dynamic_partitions(SITES.name or "sites"):
        now = landing_state(paths.site_landing_dir(site))
        before = cursors.get(site, {})
        if now == before:
            continue
        changed = sorted(k for k in now if before.get(k) != now[k])
        digest = hashlib.sha256(json.dumps(now, sort_keys=True).encode()).hexdigest()[:16]
        requests.append(
            dg.RunRequest(
                run_key=f"{site}:{digest}",
                partition_key=site,
                asset_selection=ingest_selection(
                    _latest(context, site, "pimodnn_model")[0] is not None
                ),
                tags={"thermopilot/changed": ",".join(changed)[:200], "thermopilot/site": site},
            )
        )
        cursors[site] = now
    cursor = json.dumps(cursors, sort_keys=True)
    if not requests:
        return dg.SensorResult(skip_reason="no change in any landing folder", cursor=cursor)
    return dg.SensorResult(run_requests=requests, cursor=cursor)


WEEKLY_LOCAL = (0, 3)  # Monday 03:00, each site's own wall clock


def weekly_due(sites: dict[str, str], now_utc: dt.datetime) -> dict[str, str]:
    """Sites whose local time is within the weekly hour now -> their local date (the run key):
    one schedule, evaluated hourly in UTC, serves sites in every time zone."""
    due = {}
    for site, tz in sites.items():
        local = now_utc.astimezone(ZoneInfo(tz))
        if (local.weekday(), local.hour) == WEEKLY_LOCAL:
            due[site] = local.date().isoformat()
    return due


# The UTC hours in which Monday 03:xx falls somewhere on Earth (UTC+14 .. UTC-12): Sunday
# 13:00 .. Monday 15:00 UTC. The schedule ticks hourly only there (as (Python weekday, hours));
# the UI then shows those hours, not "Every hour".
WEEKLY_WINDOWS_UTC = ((6, range(13, 24)), (0, range(0, 16)))


def weekly_cron() -> list[str]:
    cron_day = {6: 0, 0: 1}  # Python's Sunday and Monday in cron's numbering
    return [f"0 {h.start}-{h.stop - 1} * * {cron_day[d]}" for d, h in WEEKLY_WINDOWS_UTC]


@dg.schedule(
    name="weekly_retrain",
    job=retrain_job,
    cron_schedule=weekly_cron(),  # hourly in UTC, where some site may be at Monday 03:00
    execution_timezone="UTC",
    default_status=dg.DefaultScheduleStatus.RUNNING,
    description="Monday 03:00 in each site's time zone (checked hourly): retrain every site "
    "weekly, whatever the residuals say. Sites differ in time zone, so the schedule ticks every "
    "hour from Sunday 13:00 to Monday 15:00 UTC (where Monday 03:00 falls in some zone); each "
    "tick starts only the sites at their own Monday 03:00.",
)
def weekly_retrain(context: dg.ScheduleEvaluationContext) -> Any:
    resource = SiteResource()
    known = set(context.instance.get_dynamic_partitions(SITES.name or "sites"))
    zones = {}
    for name in sorted(known):
        try:
            zones[name] = resource.load(name).site.timezone
        except dg.Failure as e:  # a site file that went away: its partition stays, idle
            context.log.warning(str(e))
    now = context.scheduled_execution_time or dt.datetime.now(dt.UTC)
    due = weekly_due(zones, now)
    if not due:
        return dg.SkipReason(f"no site at Monday 03:00 local time ({len(zones)} site(s))")
    return [
        dg.RunRequest(
            run_key=f"weekly:{site}:{day}", partition_key=site, tags={"thermopilot/site": site}
        )
        for site, day in sorted(due.items())
    ]

"""The controller on the wire as the Dagster UI sees it: `served_site_sensor` reads each
site's `thermopilot serve` status (state/serve/SITE/status.json, written after every step)
and records it as an observation of the site's `deployable_controller`: the last heartbeat
and its age, the share of steps decided by the policy, relinquished or not. The decision
log's trend exports reach the warehouse through `landing_sensor`, like any export."""

from __future__ import annotations

import datetime as dt
import json

import dagster as dg

from pipeline import paths
from pipeline.defs.drift import sensor_interval_s, site_cursors
from pipeline.defs.partitions import SITES


@dg.sensor(
    minimum_interval_seconds=sensor_interval_s(),
    default_status=dg.DefaultSensorStatus.RUNNING,
    description="Each served site's last heartbeat and policy share, as an observation of "
    "its deployable_controller (from `thermopilot serve`'s status file).",
)
def served_site_sensor(context: dg.SensorEvaluationContext) -> dg.SensorResult:
    from pipeline.bms.decision_log import read_status, status_metadata

    cursors = site_cursors(context.cursor)
    events = []
    now = dt.datetime.now(dt.UTC)
    for site in context.instance.get_dynamic_partitions(SITES.name or "sites"):
        status = read_status(paths.state_dir() / "serve" / site / "status.json")
        if status is None:
            continue
        seen = {
            "run_id": status.get("run_id"),
            "steps": status.get("steps"),
            "stopped": status.get("stopped"),
        }
        md = status_metadata(status, now)
        # a new step, a stop, or a heartbeat that has just gone stale: one observation each
        seen["stale"] = md["heartbeat_stale"]
        if cursors.get(site) == seen:
            continue
        cursors[site] = seen
        events.append(
            dg.AssetObservation(asset_key="deployable_controller", partition=site, metadata=md)
        )
    return dg.SensorResult(
        asset_events=events,
        cursor=json.dumps(cursors, sort_keys=True, default=str),
        skip_reason=None if events else "no served site has a new step",
    )

"""residual_drift_sensor, case by case against cursors, on a real test instance: it reads only
model_residuals' metadata, records a boundary once, requests a retrain once per boundary, and
never again on re-evaluation or restart with the same cursor."""

from __future__ import annotations

import datetime as dt
import json
from typing import Any

import dagster as dg
import pytest

from pipeline.defs.drift import (
    NO_BOUNDARY,
    drift_tick,
    landing_sensor,
    residual_drift_sensor,
    retrain_run_config,
    weekly_due,
)
from pipeline.defs.partitions import register_sites

BASE = {"site": "virtual-office", "threshold_ratio": 2.0, "days_required": 3, "min_regime_days": 10}


def residuals(streak: int, boundary: str = "", since: float = 0.0) -> dict[str, Any]:
    return BASE | {
        "streak_days": streak,
        "suggested_boundary": boundary,
        "days_since_boundary": since,
    }


SITE = "virtual-office"


def _report(instance: dg.DagsterInstance, md: dict[str, Any], site: str = SITE) -> None:
    register_sites(instance, [site])
    instance.report_runless_asset_event(
        dg.AssetMaterialization("model_residuals", partition=site, metadata=md | {"site": site})
    )


def _tick(instance: dg.DagsterInstance, cursor: str | None) -> dg.SensorResult:
    register_sites(instance, [SITE])
    ctx = dg.build_sensor_context(cursor=cursor, instance=instance)
    return residual_drift_sensor(ctx)


def _one_site(cursor: dict[str, Any] | None) -> str | None:
    return json.dumps({SITE: cursor}) if cursor is not None else None


CASES = [
    # (residual metadata, cursor before, expected: requests, observations, skip text)
    (None, None, 0, 0, "has not been materialised"),
    (residuals(1, "2025-07-01", 1.0), None, 0, 0, "for 1 of 3 days: no drift"),
    (residuals(4, "2025-07-01", 4.0), None, 0, 1, "holds 4.0 of 10 days"),
    (residuals(12, "2025-07-01", 12.0), None, 1, 1, None),
    (residuals(12, "2025-07-01", 12.0), {"observed": ["2025-07-01"]}, 1, 0, None),
    (residuals(12, "2025-07-01", 12.0), {"requested": ["2025-07-01"]}, 0, 0, "already requested"),
    # what model_residuals writes while no streak suggested a boundary: no boundary, however
    # long the streak field reads
    (residuals(12, NO_BOUNDARY, 12.0), None, 0, 0, "for 12 of 3 days: no drift"),
]


@pytest.mark.parametrize(("md", "cursor", "n_req", "n_obs", "skip"), CASES)
def test_sensor_cases(md, cursor, n_req, n_obs, skip) -> None:
    with dg.instance_for_test() as instance:
        if md is not None:
            _report(instance, md)
        result = _tick(instance, _one_site(cursor))
        assert len(result.run_requests or []) == n_req
        assert len(result.asset_events or []) == n_obs
        if skip:
            assert skip in str(result.skip_reason)
        if n_req:
            req = result.run_requests[0]
            assert req.run_key == "virtual-office:2025-07-01" and req.partition_key == SITE
            cfg = req.run_config["ops"]["regime_windows"]["config"]
            assert cfg["record_boundary"] == "2025-07-01" and cfg["regime"] == "drift_2025-07-01"


def test_re_evaluation_with_the_same_cursor_requests_nothing_more() -> None:
    with dg.instance_for_test() as instance:
        _report(instance, residuals(12, "2025-07-01", 12.0))
        first = _tick(instance, None)
        assert len(first.run_requests) == 1
        again = _tick(instance, first.cursor)  # same materialisation: nothing new to read
        assert not again.run_requests and "no new residuals" in str(again.skip_reason)
        _report(instance, residuals(13, "2025-07-01", 13.0))  # new residuals, same boundary
        later = _tick(instance, again.cursor)
        assert not later.run_requests and "already requested" in str(later.skip_reason)
        restarted = _tick(instance, first.cursor)  # a restart resumes from the stored cursor
        assert not restarted.run_requests


def test_the_pure_decision_keeps_the_cursor_monotone() -> None:
    t = drift_tick({"storage_id": 7}, 5, residuals(12, "2025-07-01", 12.0))
    assert t.request is None and t.cursor["storage_id"] == 7


def test_retrain_config_trains_on_the_new_regime_only() -> None:
    cfg = retrain_run_config("2025-07-01", 20.0)["ops"]["regime_windows"]["config"]
    assert cfg["train_days"] + cfg["val_days"] + cfg["test_days"] <= 19
    assert min(cfg["val_days"], cfg["test_days"]) >= 3 and cfg["train_days"] >= 3


def test_each_site_drifts_on_its_own_and_keeps_its_own_cursor_entry() -> None:
    with dg.instance_for_test() as instance:
        _report(instance, residuals(12, "2025-07-01", 12.0), site="site-a")
        _report(instance, residuals(1, "2025-07-03", 1.0), site="site-b")
        first = _tick(instance, None)
        assert [(r.partition_key, r.run_key) for r in first.run_requests] == [
            ("site-a", "site-a:2025-07-01")
        ]
        cursors = json.loads(first.cursor)
        assert cursors["site-a"]["requested"] == ["2025-07-01"]
        assert cursors["site-b"]["requested"] == [] and SITE in cursors  # no residuals yet
        # site b drifts later: a run for b only, a's entry unchanged
        _report(instance, residuals(12, "2025-07-03", 12.0), site="site-b")
        second = _tick(instance, first.cursor)
        assert [r.partition_key for r in second.run_requests] == ["site-b"]
        assert json.loads(second.cursor)["site-a"] == cursors["site-a"]


def test_landing_sensor_requests_an_ingest_of_the_changed_site_only(isolated_state) -> None:
    with dg.instance_for_test() as instance:
        register_sites(instance, ["site-a", "site-b"])
        (isolated_state / "landing" / "site-a").mkdir(parents=True)
        (isolated_state / "landing" / "site-a" / "t.csv").write_text("x\n1\n")
        first = landing_sensor(dg.build_sensor_context(instance=instance))
        assert [r.partition_key for r in first.run_requests] == ["site-a"]
        quiet = landing_sensor(dg.build_sensor_context(cursor=first.cursor, instance=instance))
        assert not quiet.run_requests
        (isolated_state / "landing" / "site-b" / "u.csv").write_text("y\n2\n")
        later = landing_sensor(dg.build_sensor_context(cursor=first.cursor, instance=instance))
        assert [r.partition_key for r in later.run_requests] == ["site-b"]


def test_the_weekly_retrain_is_due_at_each_sites_own_monday_three_am() -> None:
    sites = {"ny": "America/New_York", "berlin": "Europe/Berlin", "tokyo": "Asia/Tokyo"}
    # Monday 2026-12-14 03:00 in New York is 08:00 UTC (EST, UTC-5)
    assert weekly_due(sites, dt.datetime(2026, 12, 14, 8, tzinfo=dt.UTC)) == {"ny": "2026-12-14"}
    assert weekly_due(sites, dt.datetime(2026, 12, 14, 2, tzinfo=dt.UTC)) == {
        "berlin": "2026-12-14"
    }
    assert weekly_due(sites, dt.datetime(2026, 12, 13, 18, tzinfo=dt.UTC)) == {
        "tokyo": "2026-12-14"
    }
    assert weekly_due(sites, dt.datetime(2026, 12, 14, 9, tzinfo=dt.UTC)) == {}


def test_the_residuals_plot_shows_the_threshold_the_streak_and_the_boundary() -> None:
    """model_residuals' plot: a PNG for a drifting series and for one with no day yet."""
    from pipeline.deploy.drift import Residuals
    from pipeline.deploy.drift_view import residuals_png

    daily = [
        {"date": f"2025-08-{d:02d}", "mae_c": m, "ratio": m / 0.2}
        for d, m in zip(range(1, 9), [0.2, 0.22, 0.18, 0.5, 0.6, 0.55, 0.7, 0.65], strict=True)
    ]
    rep = Residuals(daily, 0.2, 2.0, 3, 5, "2025-08-04", 5.0, 3.25)
    png = residuals_png(rep)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    empty = residuals_png(Residuals([], 0.2, 2.0, 3, 0, None, 0.0, None))
    assert empty[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_weekly_ticks_reach_monday_three_am_in_every_time_zone() -> None:
    """The schedule ticks only from Sunday 13:00 to Monday 15:00 UTC: every IANA zone's
    Monday 03:00 hour, in winter and in summer, falls on one of those ticks."""
    from zoneinfo import ZoneInfo, available_timezones

    from pipeline.defs.drift import WEEKLY_WINDOWS_UTC, weekly_cron

    assert weekly_cron() == ["0 13-23 * * 0", "0 0-15 * * 1"]
    windows = {(d, h) for d, hours in WEEKLY_WINDOWS_UTC for h in hours}
    for monday in (dt.date(2026, 12, 14), dt.date(2026, 7, 13)):
        for zone in available_timezones():
            local = dt.datetime.combine(monday, dt.time(3, 0), ZoneInfo(zone))
            utc = local.astimezone(dt.UTC)
            tick = utc.replace(minute=0) + dt.timedelta(hours=1 if utc.minute else 0)
            assert (tick.weekday(), tick.hour) in windows, (zone, utc)
            assert weekly_due({zone: zone}, tick) == {zone: monday.isoformat()}, (zone, tick)


def _site_with_retrain(folder, retrain: str):
    from pipeline.paths import PROJECT_ROOT

    text = (PROJECT_ROOT / "sites" / "virtual_office.toml").read_text()
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "site.toml").write_text(text + f'\n[drift]\nretrain = "{retrain}"\n')


@pytest.mark.parametrize(
    ("retrain", "job"), [("model", "model_retrain_job"), ("controller", "retrain_job")]
)
def test_a_drift_retrain_runs_the_job_the_site_file_chooses(tmp_path, retrain, job) -> None:
    from pipeline.defs.drift import retrain_job_name
    from pipeline.defs.site_resource import SiteResource

    _site_with_retrain(tmp_path, retrain)
    assert retrain_job_name(SITE, SiteResource(sites_dir=str(tmp_path))) == job
    # a site without a site file: the whole chain, whose first step names the missing file
    assert retrain_job_name("gone", SiteResource(sites_dir=str(tmp_path))) == "retrain_job"


def test_the_sensor_names_the_job_of_each_request() -> None:
    with dg.instance_for_test() as instance:
        _report(instance, residuals(12, "2025-07-01", 12.0))
        (req,) = _tick(instance, None).run_requests
        assert req.job_name == "retrain_job"  # sites/virtual_office.toml: the default


def test_the_model_retrain_job_is_the_model_alone() -> None:
    from pipeline.definitions import defs

    keys = defs().resolve_job_def("model_retrain_job").asset_layer.selected_asset_keys
    assert sorted(k.to_user_string() for k in keys) == [
        "consistency_report",
        "model_residuals",
        "pimodnn_model",
        "pimodnn_tuning",
        "regime_windows",
    ]


def test_an_ingest_before_the_first_model_leaves_the_residuals_out(isolated_state) -> None:
    from pipeline.definitions import defs
    from pipeline.defs.drift import ingest_selection

    job = defs().resolve_job_def("ingest_job").asset_layer.selected_asset_keys
    assert set(ingest_selection(False)) == job - {dg.AssetKey("model_residuals")}
    assert ingest_selection(True) is None  # the whole job
    with dg.instance_for_test() as instance:
        register_sites(instance, [SITE])
        (isolated_state / "landing" / SITE).mkdir(parents=True)
        (isolated_state / "landing" / SITE / "t.csv").write_text("x\n1\n")
        first = landing_sensor(dg.build_sensor_context(instance=instance))
        assert first.run_requests[0].asset_selection == ingest_selection(False)
        instance.report_runless_asset_event(
            dg.AssetMaterialization("pimodnn_model", partition=SITE)
        )
        (isolated_state / "landing" / SITE / "u.csv").write_text("y\n2\n")
        later = landing_sensor(dg.build_sensor_context(cursor=first.cursor, instance=instance))
        assert later.run_requests[0].asset_selection is None


@pytest.mark.parametrize(
    ("raw", "ok"), [(None, 60), ("10", 10), ("5", 5), ("4", None), ("ten", None)]
)
def test_the_sensor_interval_comes_from_the_environment(monkeypatch, raw, ok) -> None:
    from pipeline.defs.drift import sensor_interval_s

    if raw is None:
        monkeypatch.delenv("THERMOPILOT_SENSOR_INTERVAL_S", raising=False)
    else:
        monkeypatch.setenv("THERMOPILOT_SENSOR_INTERVAL_S", raw)
    if ok is None:
        with pytest.raises(ValueError, match="THERMOPILOT_SENSOR_INTERVAL_S"):
            sensor_interval_s()
    else:
        assert sensor_interval_s() == ok

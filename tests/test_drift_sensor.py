"""residual_drift_sensor, case by case against cursors, on a real test instance: it reads only
model_residuals' metadata, records a boundary once, requests a retrain once per boundary, and
never again on re-evaluation or restart with the same cursor."""

from __future__ import annotations

import json
from typing import Any

import dagster as dg
import pytest

from pipeline.defs.drift import drift_tick, residual_drift_sensor, retrain_run_config

BASE = {"site": "virtual-office", "threshold_ratio": 2.0, "days_required": 3, "min_regime_days": 10}


def residuals(streak: int, boundary: str = "", since: float = 0.0) -> dict[str, Any]:
    return BASE | {
        "streak_days": streak,
        "suggested_boundary": boundary,
        "days_since_boundary": since,
    }


def _report(instance: dg.DagsterInstance, md: dict[str, Any]) -> None:
    instance.report_runless_asset_event(dg.AssetMaterialization("model_residuals", metadata=md))


def _tick(instance: dg.DagsterInstance, cursor: str | None) -> dg.SensorResult:
    ctx = dg.build_sensor_context(cursor=cursor, instance=instance)
    return residual_drift_sensor(ctx)


CASES = [
    # (residual metadata, cursor before, expected: requests, observations, skip text)
    (None, None, 0, 0, "has not been materialised"),
    (residuals(1, "2025-07-01", 1.0), None, 0, 0, "for 1 of 3 days: no drift"),
    (residuals(4, "2025-07-01", 4.0), None, 0, 1, "holds 4.0 of 10 days"),
    (residuals(12, "2025-07-01", 12.0), None, 1, 1, None),
    (residuals(12, "2025-07-01", 12.0), {"observed": ["2025-07-01"]}, 1, 0, None),
    (residuals(12, "2025-07-01", 12.0), {"requested": ["2025-07-01"]}, 0, 0, "already requested"),
]


@pytest.mark.parametrize(("md", "cursor", "n_req", "n_obs", "skip"), CASES)
def test_sensor_cases(md, cursor, n_req, n_obs, skip) -> None:
    with dg.instance_for_test() as instance:
        if md is not None:
            _report(instance, md)
        result = _tick(instance, json.dumps(cursor) if cursor is not None else None)
        assert len(result.run_requests or []) == n_req
        assert len(result.asset_events or []) == n_obs
        if skip:
            assert skip in str(result.skip_reason)
        if n_req:
            req = result.run_requests[0]
            assert req.run_key == "virtual-office:2025-07-01"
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

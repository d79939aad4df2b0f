"""The paper's story through the drift loop, for real: the EnergyPlus virtual site changes
regime (people -> heat lamps) on 2025-07-01, the site file does not declare it, and the drift
sensor must find it from the production model's residuals, request one retrain, and the model
retrained on the new regime must predict it again."""

from __future__ import annotations

import datetime as dt
import json
import re
import shutil
from pathlib import Path

import dagster as dg
import duckdb
import pandas as pd
import pytest

from pipeline.defs import drift as drift_defs
from pipeline.defs import ingest as ingest_defs
from pipeline.defs import model as model_defs
from pipeline.defs import sql_assets
from pipeline.defs.io_manager import JsonIOManager
from pipeline.defs.resources import MlflowResource, WarehouseResource
from pipeline.defs.site_resource import SiteResource
from pipeline.paths import PROJECT_ROOT
from tests.dagster_sites import instance_with_sites

CHANGE = dt.date(2025, 7, 1)


def _site_without_regimes(tmp: Path) -> Path:
    text = (PROJECT_ROOT / "sites" / "virtual_office.toml").read_text()
    text = re.sub(r"\[\[regimes\]\][^\[]*", "", text)  # the change is not declared
    # the old model's daily error rises 1.5-1.9x its validation error in the first heat-lamp days
    # on this site, so this site file sets the threshold at 1.4 (the default 2 would not fire)
    text += "\n[drift]\nthreshold_ratio = 1.4\ndays = 3\nmin_regime_days = 10\n"
    path = tmp / "virtual_office_undeclared.toml"
    path.write_text(text)
    return path


SITE = "virtual-office"

ASSETS = [
    ingest_defs.raw_trends,
    *sql_assets.sql_model_assets(),
    ingest_defs.clean_15min,
    model_defs.regime_windows,
    model_defs.pimodnn_tuning,
    model_defs.pimodnn_model,
    drift_defs.model_residuals,
]


def _materialize(instance, resources, run_config=None, selection=None) -> dg.ExecuteInProcessResult:
    return dg.materialize(
        ASSETS,
        instance=instance_with_sites(SITE, instance=instance),
        resources=resources,
        run_config=run_config or {},
        selection=selection,
        partition_key=SITE,
    )


@pytest.mark.slow
def test_drift_sensor_finds_the_undeclared_regime_change(
    tmp_path: Path, isolated_state: Path
) -> None:
    from pipeline.virtual_site.simulate import simulate_site

    sim = tmp_path / "trends"
    simulate_site(days=45, start=dt.date(2025, 6, 1), regime_change=CHANGE, out_dir=sim, seed=0)
    june, july = sorted(sim.glob("*.csv"))
    site_file = _site_without_regimes(tmp_path)
    landing = isolated_state / "landing" / "virtual-office"
    landing.mkdir(parents=True)
    resources = {
        "duckdb": WarehouseResource(database=str(isolated_state / "warehouse.duckdb")),
        "site": SiteResource(site_file=str(site_file)),
        "mlflow": MlflowResource(),
        "io_manager": JsonIOManager(),
    }
    first = {
        "ops": {
            "regime_windows": {"config": {"train_days": 18, "val_days": 4, "test_days": 4}},
            "pimodnn_tuning": {"config": {"trials": 0}},  # the drift, not the tuning, is tested
            "pimodnn_model": {"config": {"epochs": 40, "patience": 6}},
        }
    }
    with dg.instance_for_test() as instance:
        # June only: people in the office, the model fits, residuals stay low
        shutil.copy(june, landing / june.name)
        assert _materialize(instance, resources, first).success
        before = drift_defs.residual_drift_sensor(dg.build_sensor_context(instance=instance))
        assert set(json.loads(before.cursor)) == {SITE}  # one cursor entry per site
        assert not before.run_requests, before.skip_reason

        # July arrives: heat lamps replace people; the old model's residuals grow
        shutil.copy(july, landing / july.name)
        keep = ("regime_windows", "pimodnn_tuning", "pimodnn_model")
        ingest_only = [k for a in ASSETS for k in a.keys if k.path[-1] not in keep]
        assert _materialize(instance, resources, selection=ingest_only).success
        tick = drift_defs.residual_drift_sensor(
            dg.build_sensor_context(cursor=before.cursor, instance=instance)
        )
        daily = JsonIOManager().value(dg.AssetKey("model_residuals"), SITE)["daily"]
        assert len(tick.run_requests) == 1 and len(tick.asset_events) == 1, (
            tick.skip_reason,
            daily,
        )
        request = tick.run_requests[0]
        boundary = dt.date.fromisoformat(request.tags["thermopilot/boundary"])
        assert abs((boundary - CHANGE).days) <= 2
        again = drift_defs.residual_drift_sensor(
            dg.build_sensor_context(cursor=tick.cursor, instance=instance)
        )
        assert not again.run_requests

        # the retrain run the sensor asked for: the boundary is recorded, the model relearns
        run_config = request.run_config
        run_config["ops"]["pimodnn_model"] = {"config": {"epochs": 40, "patience": 6}}
        run_config["ops"]["pimodnn_tuning"] = {"config": {"trials": 0}}
        retrain = [
            dg.AssetKey("regime_windows"),
            dg.AssetKey("pimodnn_tuning"),
            dg.AssetKey("pimodnn_model"),
            dg.AssetKey("model_residuals"),
        ]
        assert _materialize(instance, resources, run_config, selection=retrain).success
    with duckdb.connect(str(isolated_state / "warehouse.duckdb"), read_only=True) as con:
        rows = con.execute("select name, start_utc, source from regime_boundaries").fetchall()
    assert len(rows) == 1 and rows[0][2] == "drift_sensor"
    recorded = pd.Timestamp(rows[0][1]).tz_convert("America/New_York").date()
    assert abs((recorded - CHANGE).days) <= 2
    after = JsonIOManager().value(dg.AssetKey("model_residuals"), SITE)
    assert after["daily"] and after["last_ratio"] < after["threshold_ratio"]

"""A fleet of virtual sites: different buildings, a site file each that the pipeline loads,
and the single-building defaults unchanged. Two sites, two days each (about a second)."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from pathlib import Path

import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.site.config import load_site
from pipeline.trends import read
from pipeline.virtual_site.fleet import (
    FLEET_CLIMATES,
    FleetSite,
    fleet_specs,
    load_fleet,
    write_fleet,
)
from pipeline.virtual_site.model_file import Building, render_idf
from pipeline.virtual_site.simulate import SITE_FILE
from pipeline.virtual_site.trendlog import POINTS
from pipeline.virtual_site.weather import resolve

START = dt.date(2025, 6, 2)  # a Monday
DAYS = 2


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    out = tmp_path_factory.mktemp("fleet")
    result = write_fleet(2, DAYS, out, start=START, truth=True)
    return out, result.sites


def test_reference_office_renders_as_before() -> None:
    # the model text of the single building is what it was before the fleet existed (sha256
    # of the rendering at commit 3c149e5), so every earlier result stays bit for bit
    text = render_idf(dt.date(2025, 5, 1), 120, "America/New_York")
    assert hashlib.sha256(text.encode()).hexdigest() == (
        "a7cf8ceadd46481afd989d7d4df27816cbed04b8b1857410a77766e090c39452"
    )
    assert render_idf(START, 2, "America/Denver", building=Building()) == render_idf(
        START, 2, "America/Denver"
    )


def test_a_larger_building_scales_plan_mass_and_people() -> None:
    b = Building(floor_area_m2=320.0, max_people=20, north_axis_deg=15.0)
    text = render_idf(START, 1, "America/New_York", building=b)
    assert "  320;                      !- Floor Area {m2}" in text
    assert "  960,                     !- Volume {m3}" in text
    assert "  20, 0, 3,   20, 0, 0,   20, 16, 0,   20, 16, 3;" in text  # 2x the 10 m x 8 m plan
    assert "InternalMass, Office Furnishings, Furnishings, Office, , 240;" in text
    assert "  20,                       !- Number of People" in text
    assert "  15,                       !- North Axis {deg}" in text
    with pytest.raises(ValueError, match="floor_area_m2"):
        Building(floor_area_m2=1.0)


def test_specs_differ_and_do_not_depend_on_the_fleet_size() -> None:
    five = fleet_specs(5, seed=0)
    assert [s.weather for s in five] == list(FLEET_CLIMATES)
    assert len({s.name for s in five}) == 5 and len({s.seed for s in five}) == 5
    assert len({s.building.floor_area_m2 for s in five}) == 5
    assert fleet_specs(2, seed=0) == five[:2]
    assert fleet_specs(2, seed=1) != five[:2]  # another draw
    for s in five:
        assert s.timezone == resolve(s.weather).timezone
    assert {s.timezone for s in five} >= {"America/New_York", "America/Chicago", "America/Denver"}
    # limits scale with floor area; 62.1 outdoor air from people and area
    big, small = sorted(five, key=lambda s: s.building.floor_area_m2)[::-1][:2]
    assert big.actuators().supply_airflow_max_m3s > small.actuators().supply_airflow_max_m3s
    a = big.actuators()
    want = (2.5 * big.building.max_people + 0.3 * big.building.floor_area_m2) / 1000
    assert a.min_outdoor_airflow_m3s == pytest.approx(want, abs=1e-4)
    assert a.supply_airflow_min_occupied_m3s < a.min_outdoor_airflow_m3s * 10
    assert FleetSite.from_json(json.loads(json.dumps(big.to_json()))) == big


def test_write_fleet_writes_two_different_buildings(fleet: tuple[Path, list]) -> None:
    out, sites = fleet
    assert [m.spec.name for m in sites] == [s.name for s in fleet_specs(2)]
    truths = []
    for m in sites:
        assert m.trend_dir == out / m.spec.name and m.files
        assert all(f.parent == m.trend_dir for f in m.files)
        raw = pd.concat(pd.read_csv(f) for f in m.files)
        assert list(raw.columns) == ["timestamp", "point", "value"]
        assert set(raw["point"]) == {p.name for p in POINTS}
        truths.append(pd.read_parquet(out / "truth" / f"{m.spec.name}.parquet"))
    a, b = truths
    # different climates: different outdoor air; different sizes: different airflows
    assert (a["outdoor_temp_c"] - b["outdoor_temp_c"]).abs().mean() > 1.0
    ratio = sites[1].spec.building.floor_area_m2 / sites[0].spec.building.floor_area_m2
    assert abs(ratio - 1) > 0.3
    q_a, q_b = a["supply_airflow_m3s"].max(), b["supply_airflow_m3s"].max()
    assert (q_b / q_a > 1) == (ratio > 1)
    assert a["occupancy"].max() <= sites[0].spec.building.max_people
    assert b["occupancy"].max() <= sites[1].spec.building.max_people
    assert b["occupancy"].max() > 5 or a["occupancy"].max() > 5  # more people than the office
    # the manifest rebuilds the specs
    assert load_fleet(out) == [m.spec for m in sites]


def test_fleet_site_files_load_like_the_office(fleet: tuple[Path, list]) -> None:
    out, sites = fleet
    office = load_site(SITE_FILE)
    files = sorted((out / "sites").glob("*.toml"))
    assert [f.stem for f in files] == sorted(m.spec.name for m in sites)
    for m in sites:
        cfg = load_site(m.site_file)
        spec = m.spec
        assert cfg.site.name == spec.name and cfg.site.timezone == spec.timezone
        assert cfg.trends == office.trends
        assert {r: p.column for r, p in cfg.points.items()} == {
            r: p.column for r, p in office.points.items()
        }
        assert [r.name for r in cfg.regimes] == ["heat_lamps"]
        assert cfg.comfort == office.comfort
        assert cfg.actuators == spec.actuators()
        f = spec.building.floor_area_m2 / 80.0
        assert cfg.actuators.supply_airflow_min_occupied_m3s == pytest.approx(
            office.actuators.supply_airflow_min_occupied_m3s * f, abs=1e-4
        )
        q_max = office.actuators.supply_airflow_max_m3s * f
        assert cfg.actuators.supply_airflow_max_m3s >= q_max - 1e-4
        assert cfg.plausible_range("supply_airflow")[1] > cfg.actuators.supply_airflow_max_m3s
        assert cfg.plausible_range("occupancy")[1] >= spec.building.max_people


def test_fleet_trends_read_back_through_ingestion(fleet: tuple[Path, list]) -> None:
    _, sites = fleet
    for m in sites:
        parsed = read.read_trend_file(m.files[0], load_site(m.site_file))
        assert set(parsed.points_found) == {p.name for p in POINTS}
        assert parsed.rows_kept > 0.95 * parsed.rows_in


def test_cli_simulate_fleet(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fleet"
    argv = ["site", "simulate", "--fleet", "2", "--days", "1", "--start", str(START)]
    assert main([*argv, "--out", str(out), "--json", str(tmp_path / "f.json")]) == 0
    text = capsys.readouterr().out
    names = [s.name for s in fleet_specs(2)]
    for n in names:
        assert n in text and (out / "sites" / f"{n}.toml").exists() and any((out / n).iterdir())
    payload = json.loads((tmp_path / "f.json").read_text())
    assert [s["name"] for s in payload["sites"]] == names
    # --weather is one building's; with a fleet it is refused in one line
    assert main([*argv, "--out", str(out), "--weather", "tampa"]) == 2
    assert "--weather does not apply" in capsys.readouterr().err


def test_fan_power_follows_the_buildings_own_design_airflow() -> None:
    """A fleet AHU sized for twice the airflow draws twice the design power at its design
    point and the same cube law below it; the reference office's figures are unchanged; a
    site's [plant] fan figures win over the scaled default."""
    import numpy as np

    from pipeline.hvac.energy import REFERENCE_FAN_M3S, REFERENCE_FAN_W, Plant, fan_power_w
    from pipeline.site.config import Actuators, PlantSettings

    q = np.array([0.0, 0.14, 0.28])
    ref = Plant.of(PlantSettings(), Actuators())
    assert (ref.fan_design_w, ref.fan_design_m3s) == (250.0, 0.28)
    assert np.allclose(fan_power_w(q, ref), [0.0, 250.0 / 8, 250.0])
    big = Plant.of(PlantSettings(), Actuators(supply_airflow_max_m3s=0.56))
    assert np.allclose(fan_power_w(np.array([0.56, 0.28]), big), [500.0, 500.0 / 8])
    own = Plant.of(PlantSettings(fan_design_w=400.0, fan_design_m3s=0.4), Actuators())
    assert np.allclose(fan_power_w(np.array([0.2]), own), [50.0])
    assert (REFERENCE_FAN_W, REFERENCE_FAN_M3S) == (250.0, 0.28)

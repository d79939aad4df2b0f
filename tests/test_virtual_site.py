"""The EnergyPlus virtual site: engine, physics of the air side, baseline, trend logs.

Every EnergyPlus run here is two days or less (about half a second each).
"""

from __future__ import annotations

import datetime as dt
import threading
from dataclasses import replace
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd
import pytest

from pipeline.constants import RHO_CP
from pipeline.hvac.ahu import AhuAction, SiteObservation, air_side
from pipeline.hvac.baseline import BaselineSettings, Excitation, Guideline36Baseline
from pipeline.site.config import load_site
from pipeline.trends import read
from pipeline.virtual_site import engine as engine_mod
from pipeline.virtual_site.engine import EnergyPlusError, SimulationEnded, ZoneEngine, ZoneInputs
from pipeline.virtual_site.gains import GainsConfig, OfficeGains
from pipeline.virtual_site.simulate import SITE_FILE, run_closed_loop, simulate_site
from pipeline.virtual_site.trendlog import POINTS
from pipeline.virtual_site.weather import resolve

START = dt.date(2025, 6, 2)  # a Monday in early summer: cooling by day, quiet nights
DAYS = 2


class Replay:
    """Plays back recorded actions, optionally changed from step `branch` on."""

    def __init__(self, actions: list[AhuAction], branch: int = 0, change=None) -> None:
        self.actions, self.branch, self.change, self.k = actions, branch, change, 0

    def act(self, obs: SiteObservation) -> AhuAction:
        a = self.actions[self.k]
        if self.change is not None and self.k >= self.branch:
            a = self.change(a)
        self.k += 1
        return a


def _actions(truth: pd.DataFrame) -> list[AhuAction]:
    cols = ["supply_airflow_m3s", "outdoor_airflow_m3s", "supply_temp_c"]
    return [AhuAction(*map(float, row)) for row in truth[cols].to_numpy()]


@pytest.fixture(scope="module")
def baseline_run() -> pd.DataFrame:
    site = load_site(SITE_FILE)
    return run_closed_loop(
        Guideline36Baseline(),
        start=START,
        days=DAYS,
        comfort=site.comfort,
        limits=site.actuators,
    )


def test_two_days_have_one_row_per_15_minutes(baseline_run: pd.DataFrame) -> None:
    assert len(baseline_run) == DAYS * 96
    steps = baseline_run["ts_utc"].diff().dropna().unique()
    assert list(steps) == [pd.Timedelta(minutes=15)]
    # the run starts at local midnight (standard time; 01:00 on the daylight-saving clock)
    first = baseline_run["local_time"].iloc[0]
    assert (first.date(), first.hour) == (START, 1)
    # the zone is never sent outside plausible physics
    assert baseline_run["zone_temp_c"].between(15, 32).all()


def test_zone_receives_the_air_side_load_eplus_agrees(baseline_run: pd.DataFrame) -> None:
    """EnergyPlus's own sensible output to the zone equals rho c_p Q_sup (T_sup - T_zone)."""
    on = baseline_run[baseline_run["supply_airflow_m3s"] > 0.02]
    assert len(on) > 50
    ours, eplus = on["zone_load_w"].to_numpy(), on["eplus_zone_load_w"].to_numpy()
    # EnergyPlus uses c_p of moist air (~1.5 % above 1005 J/kg K); nothing else differs
    big = np.abs(ours) > 100
    assert np.allclose(eplus[big] / ours[big], 1.0, atol=0.03)
    off = baseline_run[baseline_run["supply_airflow_m3s"] == 0]
    assert np.allclose(off["eplus_zone_load_w"], 0.0, atol=1e-6)


def test_coil_energy_balance_is_as_computed(baseline_run: pd.DataFrame) -> None:
    df = baseline_run
    q, q_out = df["supply_airflow_m3s"], df["outdoor_airflow_m3s"]
    t_sup, t_zone, t_out = df["supply_temp_c"], df["zone_temp_c"], df["outdoor_temp_c"]
    expected_mix = np.where(
        q > 0, (q_out / q.where(q > 0)) * t_out + (1 - q_out / q) * t_zone, t_zone
    )
    assert np.allclose(df["mixed_temp_c"], expected_mix)
    assert np.allclose(df["coil_load_w"], RHO_CP * q * (t_sup - df["mixed_temp_c"]))
    # coil = zone load - outdoor-air load: the coil pays for the zone and the ventilation
    oa_load = RHO_CP * q_out * (t_out - t_zone)
    assert np.allclose(df["coil_load_w"], df["zone_load_w"] - oa_load)
    assert (q_out <= q + 1e-12).all()


def test_coil_load_is_zero_when_supply_equals_mixed_air() -> None:
    action = AhuAction(0.2, 0.05, 0.0)
    t_mix = air_side(action, zone_temp_c=24.0, outdoor_temp_c=16.0).mixed_temp_c
    assert t_mix == pytest.approx(0.25 * 16.0 + 0.75 * 24.0)
    state = air_side(replace(action, supply_temp_c=t_mix), 24.0, 16.0)
    assert state.coil_load_w == 0.0
    assert state.zone_load_w == pytest.approx(RHO_CP * 0.2 * (t_mix - 24.0))


def test_more_cooling_from_the_same_state_gives_a_lower_zone_temperature(
    baseline_run: pd.DataFrame,
) -> None:
    actions = _actions(baseline_run)
    branch = 40  # 11:00 local on day one: occupied, cooling
    horizon = 16

    def cooler(a: AhuAction) -> AhuAction:
        return AhuAction(min(a.supply_airflow_m3s + 0.08, 0.28), a.outdoor_airflow_m3s, 12.8)

    def warmer(a: AhuAction) -> AhuAction:  # less cooling: warmer supply air
        return AhuAction(a.supply_airflow_m3s, a.outdoor_airflow_m3s, a.supply_temp_c + 4.0)

    runs = {
        name: run_closed_loop(Replay(actions, branch, change), start=START, days=DAYS)
        for name, change in (("replay", None), ("cooler", cooler), ("warmer", warmer))
    }
    base = baseline_run["zone_temp_next_c"].to_numpy()
    # the engine is deterministic: the same actions reproduce the same trajectory, so the
    # branches start from the same state
    assert np.allclose(runs["replay"]["zone_temp_next_c"], base, atol=1e-9)
    for name in ("cooler", "warmer"):
        assert np.allclose(runs[name]["zone_temp_next_c"][:branch], base[:branch], atol=1e-9)
    window = slice(branch, branch + horizon)
    cool = runs["cooler"]["zone_temp_next_c"].to_numpy()[window]
    warm = runs["warmer"]["zone_temp_next_c"].to_numpy()[window]
    mid = base[window]
    assert (cool < mid - 0.05).all()
    assert (warm > mid + 0.05).all()


def test_baseline_keeps_the_zone_within_bounds_most_of_the_time(
    baseline_run: pd.DataFrame,
) -> None:
    t = baseline_run["zone_temp_c"]
    inside = (t >= baseline_run["low_c"] - 1e-9) & (t <= baseline_run["high_c"] + 1e-9)
    assert inside.mean() > 0.9
    occupied = baseline_run["occupied"]
    q = baseline_run["supply_airflow_m3s"]
    assert (q[occupied] >= 0.09 - 1e-12).all() and (q <= 0.28 + 1e-12).all()
    assert baseline_run["supply_temp_c"][q > 0].between(12.8, 32.2).all()


def test_engine_steps_stops_and_restarts_cleanly() -> None:
    w = resolve("dulles")
    with ZoneEngine(w, START, 1) as eng:
        first = eng.reset()
        a = [eng.step(ZoneInputs(0.2, 14.0)).zone_temp_c for _ in range(4)]
        again = eng.reset()  # a restart replays the run from the same initial state
        b = [eng.step(ZoneInputs(0.2, 14.0)).zone_temp_c for _ in range(4)]
        worker = eng._thread
        assert first == again and a == b
    assert worker is not None and not worker.is_alive()
    assert not [t for t in threading.enumerate() if t.name == "energyplus"]


def test_step_after_the_last_timestep_says_so() -> None:
    with ZoneEngine(resolve("dulles"), START, 1) as eng:
        eng.reset()
        for _ in range(eng.n_steps):
            eng.step(ZoneInputs(0.0, 20.0))
        with pytest.raises(SimulationEnded):
            eng.step(ZoneInputs(0.0, 20.0))


def test_engine_failure_carries_the_eplus_error_file(monkeypatch: pytest.MonkeyPatch) -> None:
    broken = engine_mod.render_idf(START, 1, "America/New_York").replace(
        "Zone,\n  Office,", "Zone,\n  Officee,", 1
    )
    monkeypatch.setattr(engine_mod, "render_idf", lambda *a, **k: broken)
    with ZoneEngine(resolve("dulles"), START, 1) as eng, pytest.raises(EnergyPlusError) as err:
        eng.reset()
    text = str(err.value)
    assert "eplusout.err" in text and "Severe" in text


def test_simulate_site_writes_bms_like_trends(tmp_path: Path) -> None:
    out = tmp_path / "landing"
    result = simulate_site(days=DAYS, start=START, out_dir=out, regime_change=START, seed=3)
    assert result.files and all(f.exists() and f.parent == out for f in result.files)
    raw = pd.concat(pd.read_csv(f) for f in result.files)
    assert list(raw.columns) == ["timestamp", "point", "value"] and len(raw) == result.rows
    site = load_site(SITE_FILE)
    names = {spec.column for spec in site.points.values()}
    assert set(raw["point"]) == names == {p.name for p in POINTS}
    assert "hvac_load" not in site.points  # the pipeline derives u from the air side
    # change-of-value logging: irregular times with seconds, and far fewer rows than polls
    zone = raw[raw["point"] == "RM-101.ZN-T"]
    ts = pd.to_datetime(zone["timestamp"])
    gaps = ts.diff().dropna().dt.total_seconds()
    assert gaps.nunique() > 20 and (ts.dt.second != 0).mean() > 0.5
    assert len(zone) < DAYS * 24 * 60 / 3
    # BMS units: degF and CFM
    normal = zone["value"][zone["value"] < 150]
    assert normal.between(60, 85).all()
    sa_cfm = raw[raw["point"] == "AHU-1.SA-CFM"]["value"]
    assert sa_cfm.max() > 0.2 / 0.00047194745 * 0.9 or sa_cfm.max() == 65535
    # regime change on the first day: nobody in, heat lamps on
    assert result.truth["occupancy"].eq(0).all() and result.truth["heat_lamp_w"].max() > 0
    # the report
    rep = result.report
    for key in ("comfort_violation_ch_per_day", "coil_energy_kwh", "peak_coil_load_kw"):
        assert key in rep and rep[key] >= 0
    assert rep["within_bounds_pct"] > 90 and rep["months"][0]["month"] == "2025-06"


def test_trends_are_seeded(tmp_path: Path) -> None:
    a = simulate_site(days=1, start=START, out_dir=tmp_path / "a", seed=5)
    b = simulate_site(days=1, start=START, out_dir=tmp_path / "b", seed=5)
    assert a.files[0].read_bytes() == b.files[0].read_bytes()


def test_trend_files_read_back_through_ingestion(tmp_path: Path) -> None:
    result = simulate_site(days=1, start=START, out_dir=tmp_path, seed=1)
    parsed = read.read_trend_file(result.files[0], load_site(SITE_FILE))
    assert set(parsed.points_found) == {p.name for p in POINTS}
    assert parsed.rows_kept > 0.95 * parsed.rows_in


def _obs(hour: int, zone: float, outdoor: float) -> SiteObservation:
    t = dt.datetime(2025, 4, 15, hour, tzinfo=ZoneInfo("America/New_York"))
    return SiteObservation(t, zone, outdoor, 300.0, 3)


def test_economizer_cools_with_outdoor_air_instead_of_the_coil() -> None:
    site = load_site(SITE_FILE)
    settings = BaselineSettings(comfort=site.comfort, limits=site.actuators)
    warm_zone = _obs(hour=14, zone=24.5, outdoor=14.0)
    plain = Guideline36Baseline(settings).act(warm_zone)
    econ = Guideline36Baseline(replace(settings, economizer=True)).act(warm_zone)
    assert plain.outdoor_airflow_m3s == pytest.approx(site.actuators.min_outdoor_airflow_m3s)
    assert econ.outdoor_airflow_m3s > 2 * plain.outdoor_airflow_m3s
    coil = {
        name: abs(air_side(a, warm_zone.zone_temp_c, warm_zone.outdoor_temp_c).coil_load_w)
        for name, a in (("plain", plain), ("econ", econ))
    }
    assert coil["econ"] < 0.2 * coil["plain"]
    # above the high limit the economizer stays at minimum outdoor air
    hot = _obs(hour=14, zone=24.5, outdoor=26.0)
    assert Guideline36Baseline(replace(settings, economizer=True)).act(hot).outdoor_airflow_m3s == (
        pytest.approx(site.actuators.min_outdoor_airflow_m3s)
    )


def test_excitation_stays_within_the_equipment_bounds() -> None:
    site = load_site(SITE_FILE)
    lim, comfort = site.actuators, site.comfort
    ctrl, exc = Guideline36Baseline(BaselineSettings(comfort, lim)), Excitation(seed=0)
    rng = np.random.default_rng(0)
    seen = []
    for k in range(2000):
        obs = _obs(hour=k % 24, zone=float(rng.uniform(19, 26)), outdoor=float(rng.uniform(-5, 35)))
        a = exc.apply(ctrl.act(obs), obs, comfort, lim)
        occupied = comfort.occupied_start_hour <= obs.local_time.hour < comfort.occupied_end_hour
        assert (lim.supply_airflow_min_occupied_m3s if occupied else 0.0) <= a.supply_airflow_m3s
        assert a.supply_airflow_m3s <= lim.supply_airflow_max_m3s
        assert 0.0 <= a.outdoor_airflow_m3s <= a.supply_airflow_m3s
        assert lim.supply_temp_min_c <= a.supply_temp_c <= lim.supply_temp_max_c
        seen.append(a.supply_temp_c)
    assert np.std(seen) > 2.0  # it does perturb


def test_regime_change_swaps_occupants_for_heat_lamps() -> None:
    gains = OfficeGains(GainsConfig(regime_change=dt.date(2025, 7, 1)), seed=0)
    tz = ZoneInfo("America/New_York")
    before = [gains.at(dt.datetime(2025, 6, 30, h, 30, tzinfo=tz)) for h in range(24)]
    after = [gains.at(dt.datetime(2025, 7, 1, h, 30, tzinfo=tz)) for h in range(24)]
    assert max(g.people for g in before) >= 3 and all(g.heat_lamp_w == 0 for g in before)
    assert all(g.people == 0 for g in after)
    assert {g.heat_lamp_w for g in after} == {0.0, 400.0}
    # the lamps give less heat than the occupants and their laptops did
    occupant_heat = sum(g.people * 120 + g.occupant_plug_w for g in before)
    assert sum(g.heat_lamp_w for g in after) < occupant_heat

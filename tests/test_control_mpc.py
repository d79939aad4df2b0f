"""The model-predictive peer (control/mpc.py) on the tests' synthetic zone: it keeps to the
site's bounds, re-plans once per knot, follows the measured temperature, repeats with its seed,
and a plan it finds scores at least as well as holding the current action."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.control.mpc import MpcController, MpcSettings
from pipeline.hvac.ahu import SiteObservation
from pipeline.hvac.policy_controller import PolicyController
from pipeline.hvac.prior_policy import prior_action
from tests.control_fixtures import zone

SMALL = MpcSettings(horizon=8, hold=4, samples=16, iterations=2, elites=4)
ABSOLUTE = MpcSettings(horizon=8, hold=4, samples=16, iterations=2, elites=4, residual_scale=0.0)


@pytest.fixture(scope="module")
def mpc_zone():
    return zone(members=2)


def _obs(clean: pd.DataFrame, row: int, tz: str, temp: float | None = None) -> SiteObservation:
    r = clean.iloc[row]
    return SiteObservation(
        local_time=pd.Timestamp(r["ts_utc"]).tz_convert(tz).to_pydatetime(),
        zone_temp_c=float(r["zone_temp_c"] if temp is None else temp),
        outdoor_temp_c=float(r["outdoor_temp_c"]),
        solar_w_m2=float(r["solar_w_m2"]),
        occupancy=int(r["occupancy"]),
    )


def _run(
    mpc_zone, steps: int, start: int = 96 * 12 + 40, settings: MpcSettings = SMALL
) -> tuple[MpcController, list]:
    site, clean, _, _, bundles = mpc_zone
    ctl = MpcController(bundles, site, clean, settings)
    actions = [ctl.act(_obs(clean, start + k, site.site.timezone)) for k in range(steps)]
    return ctl, actions


def test_mpc_actions_stay_inside_the_site_bounds_and_replan_per_knot(mpc_zone) -> None:
    site, *_ = mpc_zone
    lim = site.actuators
    ctl, actions = _run(mpc_zone, 8, settings=ABSOLUTE)
    for a in actions:
        assert 0.0 <= a.supply_airflow_m3s <= lim.supply_airflow_max_m3s
        assert 0.0 <= a.outdoor_airflow_m3s <= a.supply_airflow_m3s + 1e-12
        assert lim.supply_temp_min_c <= a.supply_temp_c <= lim.supply_temp_max_c
    assert len(ctl.seconds) == 8 and np.isfinite(ctl.seconds_per_decision())
    # one plan per knot: with absolute actions the airflow is the same for the 4 steps of an hour
    q = [round(a.supply_airflow_m3s, 9) for a in actions]
    assert len(set(q[:4])) == 1 and len(set(q[4:])) == 1
    _, residual = _run(mpc_zone, 8)  # residuals: on the rules, which follow the zone each step
    for a in residual:
        assert 0.0 <= a.supply_airflow_m3s <= lim.supply_airflow_max_m3s


def test_a_zero_residual_plan_runs_the_rules(mpc_zone, monkeypatch) -> None:
    """The residual MPC's zero plan is the rules in closed loop: the same setpoints as the rules
    as a PolicyController, step after step (the previous action carried alike)."""
    site, clean, _, _, bundles = mpc_zone
    ctl = MpcController(bundles, site, clean, SMALL)
    monkeypatch.setattr(ctl, "plan_action", lambda temp_c: np.zeros(3))
    rules = PolicyController(
        lambda o: prior_action(o, site.comfort, site.actuators), site.comfort, site.actuators
    )
    start = 96 * 12 + 40
    for k in range(6):
        obs = _obs(clean, start + k, site.site.timezone)
        assert ctl.act(obs) == rules.act(obs)


def test_mpc_repeats_with_its_seed(mpc_zone) -> None:
    _, first = _run(mpc_zone, 5)
    _, again = _run(mpc_zone, 5)
    assert first == again


def test_the_plan_scores_at_least_as_well_as_holding_the_action(mpc_zone) -> None:
    site, clean, _, _, bundles = mpc_zone
    ctl = MpcController(bundles, site, clean, SMALL)
    row = 96 * 12 + 40
    obs = _obs(clean, row, site.site.timezone)
    ctl._follow(row, obs.zone_temp_c)
    ctl.plan_action(obs.zone_temp_c)
    plan = np.repeat(ctl.plan[None], SMALL.hold, axis=1)[:, : SMALL.horizon]
    hold = np.zeros_like(plan)  # residuals: holding the rules
    got, held = ctl._returns(np.concatenate([plan, hold]), obs.zone_temp_c)
    # the elites' mean need not be a sample, so allow the noise of one re-fit
    assert got >= held - 0.05 * abs(held)


def test_mpc_needs_the_clean_tables_rows(mpc_zone) -> None:
    site, clean, _, _, bundles = mpc_zone
    ctl = MpcController(bundles, site, clean, SMALL)
    late = _obs(clean, len(clean) - 1, site.site.timezone)
    late = SiteObservation(
        late.local_time + pd.Timedelta(days=30),
        late.zone_temp_c,
        late.outdoor_temp_c,
        late.solar_w_m2,
        late.occupancy,
    )
    with pytest.raises(ValueError, match="no clean-table row"):
        ctl.act(late)

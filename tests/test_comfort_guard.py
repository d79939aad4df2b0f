"""The comfort guard (hvac/comfort_guard.py): near a comfort bound the zone gets at least the
rules' conditioning, elsewhere (and with the band 0) the policy decides; the closed-loop
controller and the bundle run it alike."""

from __future__ import annotations

import datetime as dt

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.hvac import agent_io
from pipeline.hvac.agent_io import setpoints
from pipeline.hvac.ahu import SiteObservation, supply_load_w
from pipeline.hvac.comfort import comfort_bounds
from pipeline.hvac.comfort_guard import guard
from pipeline.hvac.policy_controller import PolicyController
from pipeline.hvac.prior_policy import prior_action
from pipeline.site.config import load_site
from tests.control_fixtures import SITE_FILE

SITE = load_site(SITE_FILE)
LIM, COMFORT = SITE.actuators, SITE.comfort
IDLE = np.array([-0.5, -0.9, 0.0])  # minimum airflow, damper at its minimum, coil off
COOL_HARD = np.array([1.0, -0.9, -1.0])  # full airflow at the coldest supply


COOLING = np.array([0.0, -0.7, -1.0])  # the previous step: mid airflow at the coldest supply


def obs(zone_c: float, out_c: float, hour: float, prev: np.ndarray | None = None) -> np.ndarray:
    prev = np.zeros(3) if prev is None else prev
    return agent_io.observation(zone_c, out_c, 300.0, 3, hour, prev, COMFORT)


def zone_load(a: np.ndarray, zone_c: float, out_c: float, hour: float) -> float:
    sp = setpoints(a, hour, COMFORT, LIM, zone_c, out_c)
    return float(supply_load_w(sp.supply_airflow_m3s, sp.supply_temp_c, zone_c))


def test_near_the_upper_bound_an_idle_policy_gets_the_rules_cooling() -> None:
    hour, out_c = 14.0, 33.0
    high = comfort_bounds(hour, COMFORT)[1]
    zone_c = high - 0.1
    a, why = guard(IDLE, obs(zone_c, out_c, hour), hour, zone_c, out_c, COMFORT, LIM, 0.2)
    rules = prior_action(obs(zone_c, out_c, hour), COMFORT, LIM)[0]
    assert np.array_equal(a, rules)
    assert why == f"zone {zone_c:.2f} degC within 0.2 K of {high:g}: rules cool"
    assert zone_load(a, zone_c, out_c, hour) < zone_load(IDLE, zone_c, out_c, hour)


def test_a_policy_that_cools_harder_than_the_rules_keeps_its_action() -> None:
    hour, out_c = 14.0, 33.0
    zone_c = comfort_bounds(hour, COMFORT)[1] - 0.1
    a, why = guard(COOL_HARD, obs(zone_c, out_c, hour), hour, zone_c, out_c, COMFORT, LIM, 0.2)
    assert why is None and np.array_equal(a, COOL_HARD)


def test_near_the_lower_bound_the_rules_heat() -> None:
    hour, out_c = 9.0, 5.0
    low = comfort_bounds(hour, COMFORT)[0]
    zone_c = low + 0.05
    a, why = guard(COOL_HARD, obs(zone_c, out_c, hour), hour, zone_c, out_c, COMFORT, LIM, 0.2)
    assert why == f"zone {zone_c:.2f} degC within 0.2 K of {low:g}: rules heat"
    assert zone_load(a, zone_c, out_c, hour) > zone_load(COOL_HARD, zone_c, out_c, hour)


def test_the_band_edge_and_the_unoccupied_bounds() -> None:
    """In at exactly the band's edge, out just inside it; at night the night bounds hold. (The
    rules' loop has been cooling: under its target it holds the cooling it had.)"""
    hour, out_c = 14.0, 33.0
    high = comfort_bounds(hour, COMFORT)[1]
    for zone_c, taken in ((high - 0.2, True), (high - 0.21, False)):
        o = obs(zone_c, out_c, hour, COOLING)
        _, why = guard(IDLE, o, hour, zone_c, out_c, COMFORT, LIM, 0.2)
        assert (why is not None) is taken, zone_c
    night = 2.0
    night_high = comfort_bounds(night, COMFORT)[1]
    assert night_high > high
    _, why = guard(IDLE, obs(high, out_c, night), night, high, out_c, COMFORT, LIM, 0.2)
    assert why is None  # the occupied bound is no bound at night
    off = np.array([-1.0, -1.0, 0.0])
    zone_c = night_high - 0.1
    _, why = guard(off, obs(zone_c, out_c, night), night, zone_c, out_c, COMFORT, LIM, 0.2)
    assert why is not None and f"of {night_high:g}" in why


@settings(max_examples=150, deadline=None)
@given(
    a=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    zone_c=st.floats(15.0, 30.0),
    out_c=st.floats(-10.0, 40.0),
    hour=st.floats(0.0, 23.99),
)
def test_the_guard_only_ever_adds_conditioning(a, zone_c, out_c, hour) -> None:
    """With the band 0 nothing changes; with a band, outside it nothing changes, and inside it
    the zone load moves only towards the bound's far side (cooling near the top, heating near
    the bottom) and the action is the policy's or the rules'."""
    a = np.array(a)
    o = obs(zone_c, out_c, hour)
    same, why = guard(a, o, hour, zone_c, out_c, COMFORT, LIM, 0.0)
    assert why is None and same is a
    got, why = guard(a, o, hour, zone_c, out_c, COMFORT, LIM, 0.3)
    low, high = comfort_bounds(hour, COMFORT)
    if why is None:
        assert np.array_equal(got, a)
        return
    assert np.array_equal(got, prior_action(o, COMFORT, LIM)[0])
    before, after = zone_load(a, zone_c, out_c, hour), zone_load(got, zone_c, out_c, hour)
    if zone_c >= high - 0.3:
        assert after < before
    else:
        assert zone_c <= low + 0.3 and after > before


def test_the_policy_controller_counts_the_steps_it_guarded() -> None:
    """The closed loop's controller runs the guard with the band given, and remembers the
    action it ran (the rules', when the guard took over) as the previous action."""
    c = PolicyController(lambda o: IDLE[None], COMFORT, LIM, guard_band_k=0.2)
    t = dt.datetime(2025, 7, 15, 14, 0, tzinfo=dt.timezone(dt.timedelta(hours=-4)))
    hot = SiteObservation(t, COMFORT.occupied_high_c - 0.05, 33.0, 300.0, 3)
    fine = SiteObservation(t, COMFORT.occupied_high_c - 1.0, 33.0, 300.0, 3)
    c.act(fine)
    assert np.array_equal(c.prev, IDLE) and c.guarded == 0
    action = c.act(hot)
    assert c.steps == 2 and c.guarded == 1
    assert not np.array_equal(c.prev, IDLE)
    idle = setpoints(IDLE, 14.0, COMFORT, LIM, hot.zone_temp_c, 33.0)
    ran, idle_load = (
        float(supply_load_w(sp.supply_airflow_m3s, sp.supply_temp_c, hot.zone_temp_c))
        for sp in (action, idle)
    )
    assert ran < idle_load - 50.0  # the rules' cooling ran: at least 50 W more than idling
    off = PolicyController(lambda o: IDLE[None], COMFORT, LIM)
    off.act(hot)
    assert off.guarded == 0 and np.array_equal(off.prev, IDLE)

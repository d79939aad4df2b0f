"""The rule-based prior policy (hvac/prior_policy.py) and SAC regularised towards it
(control/prior_sac.py): each rule where it applies, and the pull actually pulling."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from stable_baselines3 import SAC

from pipeline.constants import RHO_CP
from pipeline.control.envs import EnvSource
from pipeline.control.sac import SacConfig, make_agent, prior_fn, train_agent
from pipeline.hvac import agent_io
from pipeline.hvac.ahu import coil_deadband, mixed_temp_c, supply_load_w
from pipeline.hvac.comfort import occupied_array
from pipeline.hvac.energy import Plant, coil_electric_w, fan_power_w
from pipeline.hvac.prior_policy import (
    PriorSettings,
    cheapest_supply,
    design_cooling_w,
    prior_action,
    prior_setpoints,
)
from pipeline.site.config import PlantSettings, load_site
from tests.control_fixtures import SITE_FILE, zone

SITE = load_site(SITE_FILE)
LIM, COMFORT = SITE.actuators, SITE.comfort


def rules(
    zone_c: float, outdoor_c: float, hour: float, prev: np.ndarray | None = None
) -> tuple[float, float, float]:
    q, q_out, t = prior_setpoints(
        np.array([zone_c]),
        np.array([outdoor_c]),
        np.array([hour]),
        COMFORT,
        LIM,
        prev_action=None if prev is None else np.asarray(prev, float).reshape(1, 3),
    )
    return float(q[0]), float(q_out[0]), float(t[0])


def coil_w(zone_c: float, outdoor_c: float, sp: tuple[float, float, float]) -> float:
    q, q_out, t_set = sp
    t_mix = mixed_temp_c(q, q_out, zone_c, outdoor_c)
    return float(supply_load_w(q, coil_deadband(t_set, t_mix), t_mix))


def cooling_w(zone_c: float, sp: tuple[float, float, float]) -> float:
    """The cooling a setpoint triple gives the zone (> 0 cools), as the rules count it."""
    return -float(supply_load_w(sp[0], sp[2], zone_c))


def action(zone_c: float, outdoor_c: float, hour: float, sp: tuple[float, ...]) -> np.ndarray:
    occ = occupied_array(np.array([hour]), COMFORT)
    return agent_io.from_setpoints(np.array([sp]), LIM, zone_c, outdoor_c, occ)


def test_night_flush_runs_outdoor_air_with_the_coil_off() -> None:
    """At the default half airflow (the fan's power goes with the cube, the cooling
    linearly), and at the share asked for."""
    sp = rules(zone_c=25.0, outdoor_c=18.0, hour=2.0)
    assert sp[0] == pytest.approx(0.5 * LIM.supply_airflow_max_m3s) and sp[1] == sp[0]
    assert coil_w(25.0, 18.0, sp) == 0.0
    q, q_out, _ = prior_setpoints(
        np.array([25.0]),
        np.array([18.0]),
        np.array([2.0]),
        COMFORT,
        LIM,
        PriorSettings(flush_airflow_fraction=1.0),
    )
    assert q[0] == pytest.approx(LIM.supply_airflow_max_m3s) and q_out[0] == q[0]


def test_no_flush_when_the_outdoor_air_is_not_cool_enough_or_the_zone_is_cool() -> None:
    assert rules(zone_c=25.0, outdoor_c=24.0, hour=2.0)[0] == 0.0  # fan off
    assert rules(zone_c=22.0, outdoor_c=15.0, hour=2.0)[0] == 0.0  # pre-cooled already


def test_the_cooling_loop_integrates_from_what_the_previous_action_delivered() -> None:
    """Above its target the loop adds gain x design cooling per K and step to the cooling the
    previous action gives the zone now; at the target it holds it; far under it lets go."""
    s = PriorSettings()
    target = COMFORT.occupied_high_c - s.cool_margin_k
    per_k = s.cool_gain * design_cooling_w(COMFORT, LIM)
    assert per_k == pytest.approx(s.cool_gain * RHO_CP * 0.28 * (24.0 - 12.8))
    first = rules(target + 0.1, 32.0, 14.0)  # from nothing: a tenth of a K's worth
    assert cooling_w(target + 0.1, first) == pytest.approx(0.1 * per_k, rel=1e-6)
    zone_c = target + 0.2
    prev = action(zone_c, 32.0, 14.0, (0.15, LIM.min_outdoor_airflow_m3s, 14.0))
    before = RHO_CP * 0.15 * (zone_c - 14.0)
    after = rules(zone_c, 32.0, 14.0, prev)
    assert cooling_w(zone_c, after) == pytest.approx(before + 0.2 * per_k, rel=1e-4)
    prev = action(target, 32.0, 14.0, (0.15, LIM.min_outdoor_airflow_m3s, 14.0))
    held = rules(target, 32.0, 14.0, prev)
    assert cooling_w(target, held) == pytest.approx(RHO_CP * 0.15 * (target - 14.0), rel=1e-4)
    idle = rules(target - s.cool_release_k - 0.1, 32.0, 14.0, prev)
    assert idle[0] == pytest.approx(LIM.supply_airflow_min_occupied_m3s)
    assert coil_w(target - s.cool_release_k - 0.1, 32.0, idle) == 0.0


def _brute_force_cost(demand_w: float, zone_c: float, out_c: float) -> float:
    """The least electric power [W] over a fine grid of airflows and outdoor shares that cool
    the zone by `demand_w`, the supply temperature following from the airflow (occupied)."""
    plant = Plant.of(PlantSettings(), LIM)
    best = np.inf
    for q in np.linspace(LIM.supply_airflow_min_occupied_m3s, LIM.supply_airflow_max_m3s, 2001):
        t_sup = zone_c - demand_w / (RHO_CP * q)
        if t_sup < LIM.supply_temp_min_c:
            continue
        shares = [LIM.min_outdoor_airflow_m3s] + ([q] if out_c < zone_c else [])
        for q_out in shares:
            t_mix = float(mixed_temp_c(q, q_out, zone_c, out_c))
            w = coil_electric_w(RHO_CP * q * (t_sup - t_mix), plant) + fan_power_w(q, plant)
            best = min(best, float(w))
    return best


@pytest.mark.parametrize(
    "demand_w, zone_c, out_c",
    [(600.0, 24.0, 32.0), (2500.0, 24.0, 32.0), (3000.0, 23.8, 20.0), (800.0, 23.9, 16.0)],
)
def test_the_demand_is_delivered_at_the_least_electric_power(demand_w, zone_c, out_c) -> None:
    plant = Plant.of(PlantSettings(), LIM)
    q, q_out, t_sup = (
        float(v[0])
        for v in cheapest_supply(
            np.array([demand_w]),
            np.array([zone_c]),
            np.array([out_c]),
            np.array([True]),
            LIM,
            plant,
        )
    )
    assert -float(supply_load_w(q, t_sup, zone_c)) == pytest.approx(demand_w, rel=1e-6)
    t_mix = float(mixed_temp_c(q, q_out, zone_c, out_c))
    cost = float(coil_electric_w(RHO_CP * q * (t_sup - t_mix), plant) + fan_power_w(q, plant))
    # the rules search 24 supply temperatures; the brute force 2001 airflows
    assert cost <= _brute_force_cost(demand_w, zone_c, out_c) * 1.02 + 1.0
    if out_c >= zone_c:
        assert q_out == pytest.approx(LIM.min_outdoor_airflow_m3s)  # hot outside: the minimum
    else:
        assert q_out == pytest.approx(q)  # cool outside: the economizer, all outdoor air


def test_occupied_comfortable_zone_gets_minimum_air_and_no_coil() -> None:
    sp = rules(zone_c=22.8, outdoor_c=30.0, hour=10.0)
    assert sp[0] == pytest.approx(LIM.supply_airflow_min_occupied_m3s)
    assert coil_w(22.8, 30.0, sp) == 0.0


def test_cold_zone_is_heated() -> None:
    _, _, t_sup = rules(zone_c=21.0, outdoor_c=10.0, hour=10.0)
    assert t_sup > 21.0


@settings(max_examples=60, deadline=None)
@given(
    st.floats(10, 35),
    st.floats(-10, 40),
    st.floats(0, 23.99),
    st.lists(st.floats(-1, 1), min_size=3, max_size=3),
)
@example(19.0, 0.0, 4.0, [0.0, 0.0, 0.0])  # the pre-start's edge: the hour read back to the second
@example(22.0, 10.0, 6.0, [0.0, 0.0, 0.0])  # occupancy's start
@example(22.0, 10.0, 18.0, [0.0, 0.0, 0.0])  # and end
def test_prior_actions_are_valid_and_read_the_observation_back(zone_c, out_c, hour, prev) -> None:
    """The previous action the loop integrates from is the observation's own."""
    obs = agent_io.observation(zone_c, out_c, 300.0, 2.0, hour, np.array(prev), COMFORT)
    a = prior_action(obs, COMFORT, LIM)
    assert a.shape == (1, 3) and np.all(np.abs(a) <= 1.0)
    t, t_out, h = np.array([zone_c]), np.array([out_c]), np.array([hour])
    prev_read = obs[:, -3:].astype(float)
    want = agent_io.from_setpoints(
        np.stack(prior_setpoints(t, t_out, h, COMFORT, LIM, prev_action=prev_read), -1),
        LIM,
        t,
        t_out,
        occupied_array(h, COMFORT),
    )
    assert np.allclose(a, np.clip(want, -1, 1), atol=1e-4)  # float32 observation


@pytest.fixture(scope="module")
def prior_zone():
    site, clean, spans, data, bundles = zone(members=1)
    return EnvSource(data, bundles)


def _gap(agent: SAC, source: EnvSource, obs: np.ndarray) -> float:
    prior = prior_fn(source, "rules")
    assert prior is not None
    act = agent.predict(obs, deterministic=True)[0]
    return float(np.abs(act - prior(obs)).mean())


def test_the_prior_term_pulls_the_actor_to_the_prior_and_plain_sac_is_untouched(
    prior_zone, tmp_path
) -> None:
    small = SacConfig(
        timesteps=1024, num_envs=4, learning_starts=256, batch_size=64, hidden=32, seed=3
    )
    # observations over a whole day (every hour's rules), not only the midnight starts
    core = prior_zone.core(16, seed=9)
    prior = prior_fn(prior_zone, "rules")
    assert prior is not None
    seen = [core.reset()]
    for _ in range(95):
        seen.append(core.step(prior(seen[-1])).obs)
    obs = np.concatenate(seen[::3])
    gaps = {}
    for name, weight in (("rules", 20.0), ("none", 0.0)):
        cfg = SacConfig(**{**small.to_dict(), "prior": name, "prior_weight": weight})
        fresh, _ = make_agent(prior_zone, cfg)
        agent, _ = train_agent(prior_zone, cfg)
        gaps[name] = (_gap(fresh, prior_zone, obs), _gap(agent, prior_zone, obs))
    # measured here over a day of observations: 0.63 -> 0.15 with the term, 0.63 -> 0.50
    # without (768 updates of a 32-wide actor; the rules' action is discontinuous, so a short
    # run cannot close the gap)
    before, after = gaps["rules"]
    assert after < 0.7 * before  # pulled towards the rules
    assert after < 0.7 * gaps["none"][1]  # without the term nothing pulls it there
    agent.save(tmp_path / "plain.zip")
    assert SAC.load(tmp_path / "plain.zip", device="cpu").predict(obs[:1])[0].shape == (1, 3)


def test_warm_up_collects_the_priors_actions_plus_noise(prior_zone) -> None:
    cfg = SacConfig(
        timesteps=64, num_envs=4, learning_starts=64, batch_size=32, hidden=16, prior_noise=0.0
    )
    agent, _ = train_agent(prior_zone, cfg)
    buf = agent.replay_buffer
    n = buf.pos
    obs = buf.observations[:n].reshape(-1, agent_io.N_OBS)
    acts = buf.actions[:n].reshape(-1, 3)
    prior = prior_fn(prior_zone, "rules")
    assert prior is not None
    assert np.allclose(acts, prior(obs), atol=1e-5)


def test_an_unknown_prior_is_refused(prior_zone) -> None:
    with pytest.raises(ValueError, match="unknown prior 'magic'"):
        prior_fn(prior_zone, "magic")

"""The agent as a residual on the rules (hvac/residual.py): a zero residual is the rules
exactly, in the training environment, the logged transitions and the deployable bundle, and the
bundle composes as the closed loop does."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from pipeline.control.envs import EnvSource
from pipeline.control.episodes import as_residuals, measured_transitions
from pipeline.control.reward import DEFAULT
from pipeline.control.sac import SacConfig, make_agent, prior_fn
from pipeline.deploy.bundle import make_bundle
from pipeline.deploy.runtime import from_si, load_controller
from pipeline.hvac.ahu import SiteObservation
from pipeline.hvac.policy_controller import PolicyController
from pipeline.hvac.prior_policy import prior_action
from pipeline.hvac.residual import on_rules
from pipeline.site.units import to_si
from tests.control_fixtures import zone
from tests.observations import GOOD_OBS, OBS_NOW


@pytest.fixture(scope="module")
def small():
    return zone(members=1)


def _observations(small, n: int = 64) -> np.ndarray:
    site, _, _, data, bundles = small
    core = EnvSource(data, bundles).core(n, seed=4)
    obs = core.reset()
    for _ in range(30):  # into the day: occupied hours, a loop with something to integrate
        obs = core.step(np.random.default_rng(1).uniform(-1, 1, (n, 3))).obs
    return obs


def test_a_zero_residual_is_the_rules_and_a_residual_moves_by_its_scale(small) -> None:
    site = small[0]
    obs = _observations(small)
    rules = prior_action(obs, site.comfort, site.actuators)
    zero = on_rules(obs, np.zeros((len(obs), 3)), site.comfort, site.actuators, 0.3)
    assert np.array_equal(zero, rules)
    r = np.random.default_rng(0).uniform(-1, 1, (len(obs), 3))
    moved = on_rules(obs, r, site.comfort, site.actuators, 0.3)
    assert np.array_equal(moved, np.clip(rules + 0.3 * r, -1, 1))
    beyond = on_rules(obs, 5 * r, site.comfort, site.actuators, 0.3)  # held to [-1, 1] first
    assert np.array_equal(
        beyond, on_rules(obs, np.clip(5 * r, -1, 1), site.comfort, site.actuators, 0.3)
    )


def test_the_environment_applies_the_rules_for_a_zero_residual(small) -> None:
    """The same episodes stepped with the rules' actions by an absolute core and with zeros by a
    residual core give the same temperatures, rewards and previous actions."""
    site, _, _, data, bundles = small
    absolute = EnvSource(data, bundles).core(16, seed=2)
    residual = EnvSource(data, bundles, residual_scale=0.3).core(16, seed=2)
    o_abs, o_res = absolute.reset(), residual.reset()
    for _ in range(60):
        a = absolute.step(prior_action(o_abs, site.comfort, site.actuators))
        b = residual.step(np.zeros((16, 3)))
        assert np.array_equal(a.next_temp_c, b.next_temp_c)
        assert np.array_equal(a.reward, b.reward)
        o_abs, o_res = a.obs, b.obs
        assert np.array_equal(o_abs, o_res)  # the previous action is the rules', not 0


def test_logged_transitions_become_residuals_that_rebuild_the_logged_action(small) -> None:
    site, _, _, data, _ = small
    m = measured_transitions(data, DEFAULT)
    r = as_residuals(m, site, 0.3)
    rules = prior_action(m.obs, site.comfort, site.actuators)
    keep = (np.abs((m.actions - rules) / 0.3) <= 1.0).all(axis=1)
    assert 0 < keep.sum() < len(m.actions)  # some logged actions are out of a residual's reach
    assert len(r.actions) == keep.sum() and np.all(np.abs(r.actions) <= 1.0)
    rebuilt = rules[keep] + 0.3 * r.actions
    assert np.allclose(rebuilt, m.actions[keep], atol=1e-6)  # float32 residuals
    assert np.array_equal(r.rewards, m.rewards[keep]) and np.array_equal(r.obs, m.obs[keep])


def test_the_residual_agents_prior_is_no_residual(small) -> None:
    _, _, _, data, bundles = small
    obs = _observations(small, 8)
    assert np.array_equal(
        prior_fn(EnvSource(data, bundles, residual_scale=0.3), "rules")(obs), np.zeros((8, 3))
    )


def test_a_residual_bundle_acts_as_the_closed_loop_does(small, tmp_path) -> None:
    """The bundle's action is its ONNX residual on the rules: the same setpoints as the closed
    loop's PolicyController on the torch residual composed the same way (float32 ONNX)."""
    site, _, _, data, bundles = small
    agent, _ = make_agent(
        EnvSource(data, bundles, residual_scale=0.3),
        SacConfig(num_envs=4, learning_starts=64, batch_size=64, hidden=32),
    )
    agent.learn(256)
    make_bundle(agent, site, {"note": "test"}, tmp_path / "b", residual_scale=0.3)
    deployed = load_controller(tmp_path / "b")
    assert deployed.residual_scale == 0.3

    def policy(obs: np.ndarray) -> np.ndarray:
        return on_rules(
            obs, agent.predict(obs, deterministic=True)[0], site.comfort, site.actuators, 0.3
        )

    closed = PolicyController(policy, site.comfort, site.actuators, deployed.guard_band_k)
    local = dt.datetime.fromisoformat(GOOD_OBS["timestamp"]).replace(tzinfo=deployed.tz)
    t_out = float(to_si(np.array(GOOD_OBS["outdoor_temp"]), deployed.units["outdoor_temp"]))
    for i, zone_c in enumerate((22.0, 23.5, 23.95, 24.4)):
        obs = SiteObservation(local, zone_c, t_out, GOOD_OBS["solar"], GOOD_OBS["occupancy"])
        want = closed.act(obs)
        got = deployed.act(
            GOOD_OBS | {"zone_temp": float(from_si(zone_c, deployed.units["zone_temp"]))},
            now=OBS_NOW,
        )
        assert got["decided_by"] in ("policy", "comfort_guard"), (i, got["reasons"])
        assert got["supply_airflow_m3s"] == pytest.approx(want.supply_airflow_m3s, abs=1e-4)
        assert got["supply_temp_c"] == pytest.approx(want.supply_temp_c, abs=1e-3)

"""The teacher (control/teacher.py): the hand rules with settings searched in the learned
model. Coasting rests the coil in its window only; the search keeps the grid's best held-out
return, never below the hand rules'; an agent runs on its teacher in the environment, the
logged transitions and the bundle, and a bundle's `rules` are validated (tests/test_bundle_untrusted.py)."""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import replace

import numpy as np
import pytest

from pipeline.control.envs import EnvSource
from pipeline.control.episodes import as_residuals, measured_transitions
from pipeline.control.held_out import held_out_return
from pipeline.control.reward import DEFAULT
from pipeline.control.sac import SacConfig, make_agent, train_agent
from pipeline.control.teacher import TeacherGrid, choose_teacher, teacher_action
from pipeline.deploy.bundle import make_bundle
from pipeline.deploy.runtime import from_si, load_controller
from pipeline.hvac.ahu import SiteObservation, mixed_temp_c
from pipeline.hvac.policy_controller import PolicyController
from pipeline.hvac.prior_policy import COAST_ABOVE_K, PriorSettings, prior_action, stacked
from pipeline.hvac.residual import on_rules, reaching
from pipeline.site.units import to_si
from tests.control_fixtures import zone
from tests.observations import GOOD_OBS


@pytest.fixture(scope="module")
def small():
    return zone(members=1)


def _obs(small, n: int = 48, steps: int = 70) -> np.ndarray:
    """Observations from midnight into the afternoon and evening (the coast window)."""
    site, _, _, data, bundles = small
    core = EnvSource(data, bundles).core(n, seed=5)
    obs = [core.reset()]
    rng = np.random.default_rng(2)
    for _ in range(steps):
        obs.append(core.step(rng.uniform(-1, 1, (n, 3))).obs)
    return np.concatenate(obs)


def test_coasting_rests_the_coil_in_its_window_only(small) -> None:
    site = small[0]
    from pipeline.hvac.prior_policy import prior_setpoints

    c, lim = site.comfort, site.actuators
    end = c.occupied_end_hour
    hours = np.array([end - 0.5, end - 0.25, end - 0.1, end - 1.0])
    zone_c = np.full(4, c.occupied_high_c - 0.05)  # warm, under the bound
    t_out = np.full(4, 32.0)
    hand = prior_setpoints(zone_c, t_out, hours, c, lim)
    coast = prior_setpoints(zone_c, t_out, hours, c, lim, PriorSettings(coast_minutes=20.0))
    # inside the last 20 minutes: minimum airflow and the coil off (the supply is the mixed
    # air of the minimum outdoor air), where the hand rules cool
    mixed = mixed_temp_c(
        lim.supply_airflow_min_occupied_m3s, lim.min_outdoor_airflow_m3s, zone_c, t_out
    )
    for k in (1, 2):
        assert coast[0][k] == pytest.approx(lim.supply_airflow_min_occupied_m3s)
        assert coast[2][k] == pytest.approx(mixed[k]) and hand[2][k] < zone_c[k] - 0.5
    for k in (0, 3):  # before the window: the hand rules' action exactly
        assert all(coast[i][k] == hand[i][k] for i in range(3))
    # more than COAST_ABOVE_K over the bound, the coasting loop still cools
    hot = np.full(1, c.occupied_high_c + COAST_ABOVE_K + 0.2)
    over = prior_setpoints(hot, t_out[:1], hours[1:2], c, lim, PriorSettings(coast_minutes=20.0))
    assert over[2][0] < hot[0] - 1.0  # the coil cools


def test_no_coasting_is_the_hand_rules(small) -> None:
    site = small[0]
    obs = _obs(small)
    a = prior_action(obs, site.comfort, site.actuators)
    b = prior_action(obs, site.comfort, site.actuators, PriorSettings(coast_minutes=0.0))
    assert np.array_equal(a, b)


def test_stacked_settings_run_each_setting_on_its_own_rows(small) -> None:
    site = small[0]
    obs = _obs(small, n=12, steps=30)
    grid = TeacherGrid().settings()[:5] + [PriorSettings()]
    blocks = np.concatenate([obs] * len(grid))
    one_call = prior_action(blocks, site.comfort, site.actuators, stacked(grid, len(obs)))
    each = [prior_action(obs, site.comfort, site.actuators, s) for s in grid]
    assert np.array_equal(one_call, np.concatenate(each))  # elementwise: exactly the same
    assert not np.array_equal(each[0], each[-1])  # and the settings do differ


def test_the_teacher_is_the_grids_best_held_out_return(small) -> None:
    _, _, _, data, bundles = small
    assert len(data.val_starts) > 0
    source = EnvSource(data, bundles, DEFAULT, margin_c=0.1, residual_scale=0.3)
    grid = TeacherGrid(cool_margin_k=(0.05, 0.15), prestart_hours=(1.5,), coast_minutes=(0, 30))
    t = choose_teacher(source, grid)
    assert len(t.table) == 4
    values = {(r["cool_margin_k"], r["coast_minutes"]): r["held_out_return"] for r in t.table}
    best = max(values, key=values.get)  # type: ignore[arg-type]
    assert (t.settings.cool_margin_k, t.settings.coast_minutes) == best
    assert t.held_out_return == max(values.values())
    # recomputed independently: the hand rules as a zero residual, and the chosen teacher
    hand = held_out_return(lambda o: np.zeros((len(o), 3)), source)
    assert t.rules_held_out_return == pytest.approx(hand, abs=1e-4)
    assert t.held_out_return >= t.rules_held_out_return  # the hand rules are in the grid
    again = held_out_return(teacher_action(source, t.settings), source)
    assert again == pytest.approx(t.held_out_return, abs=1e-4)


def test_a_residual_reaches_the_teacher_from_the_hand_rules(small) -> None:
    site = small[0]
    obs = _obs(small)
    s = PriorSettings(cool_margin_k=0.05, prestart_hours=0.5, coast_minutes=30.0)
    want = prior_action(obs, site.comfort, site.actuators, s)
    hand = prior_action(obs, site.comfort, site.actuators)
    r = reaching(want, hand, 0.3)
    got = on_rules(obs, r, site.comfort, site.actuators, 0.3)
    inside = (np.abs(want - hand) <= 0.3).all(axis=1)
    assert 0 < inside.sum() < len(obs)  # some departures are beyond a 0.3 residual's reach
    assert np.allclose(got[inside], want[inside], atol=1e-12)
    assert np.all(np.abs(got - want) <= np.abs(hand - want) + 1e-12)  # never further away


def test_an_agent_runs_on_its_teacher_in_the_environment_and_the_replay(small) -> None:
    site, _, _, data, bundles = small
    s = PriorSettings(cool_margin_k=0.05, prestart_hours=0.5, coast_minutes=30.0)
    absolute = EnvSource(data, bundles).core(16, seed=2)
    on_teacher = EnvSource(data, bundles, residual_scale=0.3, rules=s).core(16, seed=2)
    o_abs, _ = absolute.reset(), on_teacher.reset()
    for _ in range(80):
        a = absolute.step(prior_action(o_abs, site.comfort, site.actuators, s))
        b = on_teacher.step(np.zeros((16, 3)))
        assert np.array_equal(a.next_temp_c, b.next_temp_c) and np.array_equal(a.obs, b.obs)
        o_abs = a.obs
    m = measured_transitions(data, DEFAULT)
    r = as_residuals(m, site, 0.3, s)
    base = prior_action(r.obs, site.comfort, site.actuators, s)
    rebuilt = base + 0.3 * r.actions
    kept = as_residuals(m, site, 0.3)  # on the hand rules: another set of reachable rows
    assert len(r.actions) != len(kept.actions) or not np.array_equal(r.actions, kept.actions)
    logged = {o.tobytes(): a for o, a in zip(m.obs, m.actions, strict=True)}
    assert np.allclose(rebuilt, [logged[o.tobytes()] for o in r.obs], atol=1e-6)


def test_training_with_the_teacher_records_it_and_runs_on_it(small) -> None:
    _, _, _, data, bundles = small
    source = EnvSource(data, bundles, DEFAULT, margin_c=0.1, residual_scale=0.3)
    cfg = SacConfig(timesteps=128, num_envs=4, learning_starts=64, batch_size=32, hidden=16)
    assert cfg.prior == "teacher"
    _, training = train_agent(source, cfg)
    assert training.teacher is not None
    assert training.teacher == choose_teacher(source).to_dict()
    # no held-out episode: nothing to choose on, the hand rules
    bare = replace(source, data=replace(data, val_starts=np.zeros(0, dtype=np.int64)))
    assert train_agent(bare, cfg)[1].teacher is None


def test_a_teacher_bundle_composes_on_the_teacher(small, tmp_path) -> None:
    site, _, _, data, bundles = small
    s = PriorSettings(cool_margin_k=0.05, prestart_hours=0.5, coast_minutes=30.0)
    agent, _ = make_agent(
        EnvSource(data, bundles, residual_scale=0.3, rules=s),
        SacConfig(num_envs=4, learning_starts=64, batch_size=64, hidden=16, prior="rules"),
    )
    rules = {"cool_margin_k": 0.05, "prestart_hours": 0.5, "coast_minutes": 30.0}
    make_bundle(agent, site, {"note": "test"}, tmp_path / "b", 0.3, rules)
    deployed = load_controller(tmp_path / "b")
    assert deployed.rules == replace(PriorSettings(), **rules)

    # it decides as the closed loop does on the teacher (composition and guard alike)
    def policy(obs: np.ndarray) -> np.ndarray:
        r = agent.predict(obs, deterministic=True)[0]
        return on_rules(obs, r, site.comfort, site.actuators, 0.3, s)

    closed = PolicyController(policy, site.comfort, site.actuators, deployed.guard_band_k, s)
    t_out = float(to_si(np.array(GOOD_OBS["outdoor_temp"]), deployed.units["outdoor_temp"]))
    for when in ("2025-07-01T17:50:00", "2025-07-01T05:00:00", "2025-07-01T12:00:00"):
        local = dt.datetime.fromisoformat(when).replace(tzinfo=deployed.tz)
        now = local.astimezone(dt.UTC)
        for zone_c in (22.0, 23.9, 24.3):
            want = closed.act(SiteObservation(local, zone_c, t_out, 300.0, 1))
            obs = GOOD_OBS | {
                "zone_temp": float(from_si(zone_c, deployed.units["zone_temp"])),
                "solar": 300.0,
                "occupancy": 1,
                "timestamp": local.isoformat(),
            }
            got = deployed.act(obs, now=now)
            assert got["decided_by"] in ("policy", "comfort_guard"), got["reasons"]
            assert got["supply_airflow_m3s"] == pytest.approx(want.supply_airflow_m3s, abs=1e-4)
            assert got["supply_temp_c"] == pytest.approx(want.supply_temp_c, abs=1e-3)
    hand = tmp_path / "hand"
    make_bundle(agent, site, {"note": "test"}, hand, 0.3)
    assert load_controller(hand).rules is None
    assert "rules" not in json.loads((hand / "bundle.json").read_text())

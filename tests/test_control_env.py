"""The control environment: reward terms against hand-computed values, the site's bounds on
every action, the APIs (gymnasium single and vector, SB3 VecEnv), hybrid replay batches, and
episodes that never touch the days the closed loop is evaluated on."""

from __future__ import annotations

import datetime as dt
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.control import reward as R
from pipeline.control.closed_loop import first_test_day
from pipeline.control.envs import ENV_ID, EnvSource, ZoneEnv, ZoneVecEnv
from pipeline.control.episodes import EPISODE_STEPS, measured_transitions
from pipeline.control.replay import HybridReplayBuffer
from pipeline.hvac import agent_io
from pipeline.hvac.ahu import clip_arrays, mixed_temp_c
from pipeline.site.config import load_site
from tests.control_fixtures import SITE_FILE, zone


@pytest.fixture(scope="module")
def env_zone():
    return zone(members=2)


# --- reward terms, by hand ---------------------------------------------------------------


def test_comfort_violation_is_degf_outside_the_bounds() -> None:
    got = R.comfort_violation_f([25.0, 21.0, 22.5], [21.7, 21.7, 21.7], [24.0, 24.0, 24.0])
    assert got == pytest.approx([1.8, 0.7 * 1.8, 0.0])


def test_action_violation_counts_cfm_and_degf_removed_by_the_clip() -> None:
    cfm, f = R.action_violation(([0.05], [0.06], [35.0]), ([0.09], [0.06], [32.2]))
    assert cfm == pytest.approx([0.04 * 2118.880003])
    assert f == pytest.approx([2.8 * 1.8])


def test_action_violation_adds_both_airflows_cuts_and_pairs_only_equal_lengths() -> None:
    # both airflows cut (Q_sup raised to its minimum, Q_out lowered to Q_max): the sum counts
    cfm, f = R.action_violation(([0.05], [0.30], [35.0]), ([0.09], [0.28], [32.2]))
    assert cfm == pytest.approx([(0.04 + 0.02) * 2118.880003])
    assert f == pytest.approx([2.8 * 1.8])
    with pytest.raises(ValueError):  # three setpoints against two: not a pair of actions
        R.action_violation(([0.05], [0.30], [35.0]), ([0.09], [0.28]))


def test_smoothness_is_the_sum_of_absolute_changes_for_one_step_or_many() -> None:
    a, prev = [0.5, -0.5, 0.2], [0.1, 0.3, -0.4]
    assert R.smoothness([a], [prev]) == pytest.approx([0.4 + 0.8 + 0.6])
    assert R.smoothness(a, prev) == pytest.approx(0.4 + 0.8 + 0.6)  # one step's (3,) action


def test_the_bonus_and_the_action_term_inside_the_bounds() -> None:
    """Inside the bounds: no clip earns the bonus; a clip of an airflow and of the supply
    temperature loses it and costs r2 per CFM plus r2 per degF."""
    w = R.PAPER
    common = {
        "temp_c": np.array([23.0]),
        "low_c": np.array([21.7]),
        "high_c": np.array([24.0]),
        "coil_load_w": np.array([0.0]),
        "action": np.array([[0.0, 0.0, 0.0]]),
        "prev_action": np.array([[0.0, 0.0, 0.0]]),
    }
    ok = (np.array([0.1]), np.array([0.02]), np.array([14.0]))
    clean = R.reward_terms(w, wanted=ok, applied=ok, **common)
    assert clean.bonus == pytest.approx([w.bonus]) and clean.action == pytest.approx([0.0])
    cut = R.reward_terms(
        w,
        wanted=(np.array([0.05]), np.array([0.02]), np.array([35.0])),
        applied=(np.array([0.09]), np.array([0.02]), np.array([32.2])),
        **common,
    )
    assert cut.bonus == pytest.approx([0.0])
    want = w.action_airflow * 0.04 * 2118.880003 + w.action_temp * 2.8 * 1.8
    assert cut.action == pytest.approx([want])


def test_energy_airflow_bonus_and_smoothness() -> None:
    assert R.energy_kw([-2500.0, 1200.0]) == pytest.approx([2.5, 1.2])  # cooling costs too
    assert R.airflow_cfm([0.1]) == pytest.approx([211.8880003])
    assert R.comfort_bonus([0.0, 0.0, 0.3], [0.0, 5.0, 0.0], [0.0, 0.0, 0.0]).tolist() == [1, 0, 0]
    assert R.smoothness([[0.5, -0.5, 0.0]], [[0.0, 0.0, 1.0]]) == pytest.approx([2.0])


def test_reward_is_the_weighted_sum_of_eq_10() -> None:
    w = R.PAPER
    terms = R.reward_terms(
        w,
        temp_c=np.array([24.5]),
        low_c=np.array([21.7]),
        high_c=np.array([24.0]),
        wanted=(np.array([0.1]), np.array([0.02]), np.array([14.0])),
        applied=(np.array([0.1]), np.array([0.02]), np.array([14.0])),
        coil_load_w=np.array([-2000.0]),
        action=np.array([[0.1, 0.0, 0.0]]),
        prev_action=np.array([[0.0, 0.0, 0.0]]),
    )
    expected = -0.1 * 0.9 + 0.0 - 1e-4 * 2.0 - 2.5e-5 * 211.8880003 + 0.0 - 1e-3 * 0.1
    assert terms.total == pytest.approx([expected])


def test_default_preset_changes_energy_basis_and_two_weights() -> None:
    changed = {k for k, v in R.DEFAULT.to_dict().items() if R.PAPER.to_dict()[k] != v}
    assert changed == {"energy", "comfort", "energy_basis"}
    assert (R.PAPER.energy_basis, R.DEFAULT.energy_basis) == ("coil", "electric")
    assert (R.DEFAULT.energy, R.DEFAULT.comfort) == (-0.24, -1.0)
    # the baseline's ~0.4 kW mean electric demand weighs 0.3-3x the comfort bonus
    assert 0.3 <= abs(R.DEFAULT.energy) * 0.4 / R.DEFAULT.bonus <= 3.0


def test_the_electric_energy_term_is_the_metered_power() -> None:
    """l_e on the electric basis is the step's electric kW, not the coil's thermal kW; the
    paper's basis ignores the electric power it is given."""
    common = {
        "temp_c": np.array([23.0]),
        "low_c": np.array([21.7]),
        "high_c": np.array([24.0]),
        "wanted": (np.array([0.1]), np.array([0.02]), np.array([14.0])),
        "applied": (np.array([0.1]), np.array([0.02]), np.array([14.0])),
        "coil_load_w": np.array([-3000.0]),
        "action": np.array([[0.0, 0.0, 0.0]]),
        "prev_action": np.array([[0.0, 0.0, 0.0]]),
        "electric_w": np.array([1250.0]),
    }
    assert R.reward_terms(R.DEFAULT, **common).energy == pytest.approx([-0.24 * 1.25])
    assert R.reward_terms(R.PAPER, **common).energy == pytest.approx([-1e-4 * 3.0])
    with pytest.raises(ValueError, match="^electric energy basis needs the step's electric power$"):
        R.reward_terms(R.DEFAULT, **(common | {"electric_w": None}))


def test_electric_power_is_coil_over_cop_plus_cube_law_fan() -> None:
    from pipeline.hvac.energy import Plant, electric_power_w

    plant = Plant(cop_heating=4.0, cop_cooling=2.5, fan_design_w=250.0, fan_design_m3s=0.28)
    got = electric_power_w([2000.0, -2000.0, 0.0], [0.28, 0.14, 0.0], plant)
    assert got == pytest.approx([2000 / 4 + 250, 2000 / 2.5 + 250 / 8, 0.0])


# --- the environment ---------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    arrays(np.float64, (16, 3), elements=st.floats(-1, 1)),
    st.floats(0, 23.75),
    st.floats(15, 32),
    st.floats(-10, 40),
)
def test_actions_always_land_inside_the_site_bounds(action, hour, zone_c, out_c) -> None:
    lim = load_site(SITE_FILE).actuators
    occupied = np.full(16, 6 <= hour < 18)
    wanted = agent_io.to_setpoints(action, lim, zone_c, out_c, occupied)
    q_sup, q_out, t_sup = clip_arrays(*wanted, lim, occupied, True)
    q_min = lim.supply_airflow_min_occupied_m3s if 6 <= hour < 18 else 0.0
    assert (q_sup >= q_min).all() and (q_sup <= lim.supply_airflow_max_m3s).all()
    assert (q_out >= 0).all() and (q_out <= q_sup).all()
    assert ((t_sup >= lim.supply_temp_min_c) & (t_sup <= lim.supply_temp_max_c)).all()
    if 6 <= hour < 18:  # minimum outdoor air while occupied
        assert (q_out >= min(lim.min_outdoor_airflow_m3s, q_min)).all()


@settings(max_examples=40, deadline=None)
@given(
    arrays(np.float64, (8, 3), elements=st.floats(-0.75, 1)),
    st.booleans(),
    st.floats(18, 30),
    st.floats(5, 35),
)
@example(  # the band's edge: coil off, and the inverse gives 0 (found by hypothesis)
    np.array([[0.0, 0.0, 0.1]] + [[0.0, 0.0, 0.0]] * 7), False, 18.0, 14.0
)
def test_supply_action_is_relative_to_the_mixed_air(action, occupied, zone_c, out_c) -> None:
    lim = load_site(SITE_FILE).actuators
    occ = np.full(8, occupied)
    q_sup, q_out, t_sup = agent_io.to_setpoints(action, lim, zone_c, out_c, occ)
    run = clip_arrays(q_sup, q_out, t_sup, lim, occ, True)
    mix = np.clip(mixed_temp_c(run[0], run[1], zone_c, out_c), 12.8, 32.2)
    off = np.abs(action[:, 2]) <= agent_io.COIL_OFF_BAND  # the closed band: its edges too
    assert np.allclose(t_sup[off], mix[off])  # coil off at one fixed action
    assert (
        t_sup[action[:, 2] <= -agent_io.COIL_OFF_BAND] <= mix[action[:, 2] <= -0.1] + 1e-9
    ).all()
    ends = agent_io.to_setpoints(
        np.array([[0.5, 0.5, -1.0], [0.5, 0.5, 1.0]]), lim, zone_c, out_c, occ[:2]
    )
    assert ends[2] == pytest.approx([lim.supply_temp_min_c, lim.supply_temp_max_c])
    # the inverse gives the action back (airflows above the off band, supply off the band)
    back = agent_io.from_setpoints(np.stack([q_sup, q_out, t_sup], -1), lim, zone_c, out_c, occ)
    inside = (mix > lim.supply_temp_min_c + 0.5) & (mix < lim.supply_temp_max_c - 0.5)
    keep = ~off & inside & (q_sup >= run[0] - 1e-12) & (q_out <= q_sup)
    assert np.allclose(back[keep], action[keep], atol=1e-9)


def test_check_env_passes(env_zone) -> None:
    from stable_baselines3.common.env_checker import check_env

    site, clean, spans, data, bundles = env_zone
    check_env(ZoneEnv(EnvSource(data, bundles)), warn=True)


def test_episodes_last_192_steps_and_truncate(env_zone) -> None:
    _, _, _, data, bundles = env_zone
    env = ZoneEnv(EnvSource(data, bundles))
    env.reset(seed=3)
    flags = [env.step(env.action_space.sample())[3] for _ in range(EPISODE_STEPS)]
    assert flags == [False] * (EPISODE_STEPS - 1) + [True]


def test_make_vec_steps_n_zones_in_one_call(env_zone) -> None:
    _, _, _, data, bundles = env_zone
    envs = gym.make_vec(
        ENV_ID, num_envs=8, vectorization_mode="vector_entry_point", source=EnvSource(data, bundles)
    )
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (8, agent_io.N_OBS)
    obs, reward, term, trunc, info = envs.step(np.zeros((8, 3), np.float32))
    assert reward.shape == (8,) and not term.any() and not trunc.any()


def test_sb3_vecenv_autoresets_with_terminal_observation(env_zone) -> None:
    _, _, _, data, bundles = env_zone
    env = ZoneVecEnv(EnvSource(data, bundles), num_envs=4)
    env.reset()
    for _ in range(EPISODE_STEPS - 1):
        _, _, dones, _ = env.step(np.zeros((4, 3), np.float32))
        assert not dones.any()
    obs, _, dones, infos = env.step(np.zeros((4, 3), np.float32))
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert all(i["terminal_observation"].shape == (agent_io.N_OBS,) for i in infos)
    assert env.core.t == 0  # the returned observation is the next episode's first


def test_same_seed_same_rollout(env_zone) -> None:
    _, _, _, data, bundles = env_zone
    runs = []
    for _ in range(2):
        core = EnvSource(data, bundles, penalty_per_f=0.1).core(4, seed=7)
        core.reset()
        runs.append([core.step(np.full((4, 3), 0.2)).reward for _ in range(10)])
    assert np.array_equal(np.array(runs[0]), np.array(runs[1]))


def test_more_cooling_lowers_the_next_temperature_in_the_env(env_zone) -> None:
    _, _, _, data, bundles = env_zone
    temps = []
    for t_sup in (0.5, -1.0):  # same airflow, colder supply air
        core = EnvSource(data, bundles).core(6, seed=1)
        core.reset()
        temps.append(core.step(np.tile([0.6, -1.0, t_sup], (6, 1))).next_temp_c)
    assert (temps[1] < temps[0]).all()


def test_evaluation_days_never_overlap_training_episodes(env_zone) -> None:
    site, clean, spans, data, _ = env_zone
    first_eval = first_test_day(spans, site.site.timezone)
    last_episode_day = max(dt.date.fromisoformat(d) for d in data.start_days())
    assert last_episode_day + dt.timedelta(days=EPISODE_STEPS // 96) <= first_eval
    assert (data.starts + EPISODE_STEPS <= spans.train.stop).all()
    assert len(data.val_starts) and (data.val_starts >= spans.val.start).all()
    assert (data.val_starts + EPISODE_STEPS <= spans.val.stop).all()


# --- hybrid replay -----------------------------------------------------------------------


def _filled(env: ZoneVecEnv, size: int, measured, share: float, steps: int) -> HybridReplayBuffer:
    """A hybrid buffer of `size` holding `steps` vector steps of zero actions in `env`."""
    buf = HybridReplayBuffer(
        size,
        env.observation_space,
        env.action_space,
        device="cpu",
        n_envs=env.num_envs,
        measured=measured,
        measured_share=share,
    )
    obs = env.reset()
    zero = np.zeros((env.num_envs, 3), np.float32)
    for _ in range(steps):
        nxt, rew, done, infos = env.step(zero)
        buf.add(obs, nxt, zero, rew, done, infos)
        obs = nxt
    return buf


def _first(m, n: int):
    """The first `n` of the measured transitions."""
    return replace(
        m, obs=m.obs[:n], actions=m.actions[:n], rewards=m.rewards[:n], next_obs=m.next_obs[:n]
    )


def test_hybrid_batches_hold_the_configured_measured_share(env_zone) -> None:
    _, _, _, data, bundles = env_zone
    measured = measured_transitions(data, R.DEFAULT)
    assert len(measured.rewards) > 100 and (np.abs(measured.actions) <= 1).all()
    env = ZoneVecEnv(EnvSource(data, bundles), num_envs=4)
    buf = _filled(env, 1000, measured, 0.25, steps=50)
    batch = buf.sample(64)
    assert batch.observations.shape == (64, agent_io.N_OBS) and buf.n_measured(64) == 16
    # exactly the share, and where: the simulated rows first (their actions were all zero),
    # then the measured ones (a logged observation with its logged action)
    real = torch.from_numpy(np.concatenate([measured.obs, measured.actions], 1)).float()
    rows = torch.cat([batch.observations, batch.actions], 1)
    from_measured = [(real == r).all(1).any().item() for r in rows]
    assert from_measured == [False] * 48 + [True] * 16
    for share, size, k in [(0.0, 64, 0), (0.5, 64, 32), (0.1, 1024, 102), (0.9, 10, 9)]:
        buf.measured_share = share
        assert buf.n_measured(size) == k and len(buf.sample(size).rewards) == size


def test_hybrid_replay_refuses_a_share_it_cannot_draw(env_zone) -> None:
    _, _, _, data, bundles = env_zone
    env = ZoneVecEnv(EnvSource(data, bundles), num_envs=2)
    spaces = (100, env.observation_space, env.action_space)
    measured = measured_transitions(data, R.DEFAULT)
    plain = HybridReplayBuffer(*spaces, device="cpu", n_envs=2)  # the default: no share
    assert plain.measured_share == 0.0 and plain.n_measured(64) == 0
    HybridReplayBuffer(*spaces, device="cpu", n_envs=2, measured=measured, measured_share=0.0)
    for share in (1.0, 1.5, -0.1):
        with pytest.raises(ValueError, match=rf"^measured_share must be in \[0, 1\), got {share}$"):
            HybridReplayBuffer(
                *spaces, device="cpu", n_envs=2, measured=measured, measured_share=share
            )
    empty = _first(measured, 0)
    for none in (None, empty):
        with pytest.raises(ValueError, match="^measured_share > 0 needs measured transitions$"):
            HybridReplayBuffer(*spaces, device="cpu", n_envs=2, measured=none, measured_share=0.1)


def test_hybrid_replay_draws_one_measured_row_and_repeats_its_draws(env_zone) -> None:
    """A batch with one measured row has the batch's size; a single logged transition is drawn
    (index 0 is drawable); every field is float32; two buffers draw the same rows."""
    _, _, _, data, bundles = env_zone
    measured = measured_transitions(data, R.DEFAULT)
    env = ZoneVecEnv(EnvSource(data, bundles), num_envs=2)
    one = _first(measured, 1)
    batches = []
    for m in (measured, measured, one):
        buf = _filled(env, 100, m, 0.1, steps=5)
        batch = buf.sample(10)
        assert len(batch.rewards) == 10 and buf.n_measured(10) == 1
        assert all(t.dtype == torch.float32 for t in batch[:5])
        batches.append(batch)
    assert torch.equal(batches[0].observations[-1], batches[1].observations[-1])  # seeded
    assert torch.equal(batches[2].observations[-1], torch.from_numpy(one.obs[0]).float())


def test_the_exploitation_guard_costs_lambda_times_the_spread_in_degf(env_zone) -> None:
    """Two members with a known spread (each stepped alone from the same state): the reward
    with the guard is the reward without it minus lambda x |T0 - T1| in degF, and each episode
    follows its own member for all of its steps."""
    _, _, _, data, bundles = env_zone
    starts, members = data.starts[:2], np.array([0, 1])
    action = np.tile(np.array([[0.6, -0.4, -0.7]]), (2, 1))

    def run(bs, lam, ms):
        core = EnvSource(data, bs, penalty_per_f=lam).core(2)
        core.reset(starts, ms)
        out = [core.step(action) for _ in range(3)]
        return out, core

    alone = [run([b], 0.0, np.zeros(2, int))[0] for b in bundles]
    free, _ = run(bundles, 0.0, members)
    guarded, core = run(bundles, 2.5, members)
    assert list(core.member) == [0, 1]  # one member per episode, all episode long
    for k in range(3):
        t0, t1 = alone[0][k].next_temp_c, alone[1][k].next_temp_c
        if k == 0:  # from the same state, the spread is the members' disagreement
            spread = np.abs(t0 - t1)
            assert guarded[k].spread_c == pytest.approx(spread, abs=1e-6) and spread.max() > 0
        want = free[k].reward - 2.5 * guarded[k].spread_c * 1.8
        assert guarded[k].reward == pytest.approx(want, abs=1e-4)
        # the next state is the episode's own member's prediction
        assert guarded[k].next_temp_c[0] == pytest.approx(free[k].next_temp_c[0], abs=1e-9)
    assert guarded[0].next_temp_c[0] == pytest.approx(alone[0][0].next_temp_c[0], abs=1e-6)
    assert guarded[0].next_temp_c[1] == pytest.approx(alone[1][0].next_temp_c[1], abs=1e-6)


def test_measured_transitions_skip_steps_whose_next_weather_is_missing(env_zone) -> None:
    """A disturbance missing at k + 1 leaves a NaN in the next observation: that logged step
    is not a transition (one NaN in the replay buffer turns the SAC actor's output to NaN)."""
    from dataclasses import replace

    from pipeline.control.episodes import logged_rows
    from pipeline.modnn.windows import W_SLICE

    _, _, _, data, _ = env_zone
    before = logged_rows(data)
    k = int(before[len(before) // 2])
    features = data.features.copy()
    features[k + 1, W_SLICE.start] = np.nan  # outdoor temperature of the next step, only
    holed = replace(data, features=features)
    after = logged_rows(holed)
    assert k not in after and k + 1 not in after and len(after) == len(before) - 2
    measured = measured_transitions(holed, R.DEFAULT)
    for v in (measured.obs, measured.actions, measured.rewards, measured.next_obs):
        assert np.isfinite(v).all()


def test_the_thread_rule_stays_within_its_bounds_and_restores_torch() -> None:
    import torch

    from pipeline.control.threads import threads_for, torch_threads

    for asked in (1, 2, 0):
        n, why = threads_for(asked, sample_s=0.05)
        assert 1 <= n <= (asked or n) and str(n) in why
    before = torch.get_num_threads()
    with torch_threads(1) as (n, _):
        assert torch.get_num_threads() == n == 1
    assert torch.get_num_threads() == before

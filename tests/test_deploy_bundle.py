"""The controller bundle: ONNX equals torch, loading imports no training stack, a changed file
fails its checksum, and the shield keeps every action inside the bounds whatever comes in."""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.control.envs import EnvSource
from pipeline.control.sac import SacConfig, make_agent
from pipeline.deploy.bundle import make_bundle
from pipeline.deploy.runtime import BundleError, DeployedController, load_controller
from pipeline.hvac import agent_io
from pipeline.hvac.agent_io import setpoints
from pipeline.hvac.ahu import COIL_DEADBAND_K, SiteObservation
from pipeline.hvac.baseline import BaselineSettings, Guideline36Baseline
from pipeline.hvac.comfort import local_hour, occupied_array
from pipeline.hvac.comfort_guard import guard
from pipeline.site.units import to_si
from tests.control_fixtures import zone
from tests.observations import GOOD_OBS, OBS_NOW

# `make mutation` runs these once per mutant of the shield: a smaller draw there (each drawn
# case still checks every bound), the full one in `make test`
EXAMPLES = (25, 25) if "MUTANT_UNDER_TEST" in os.environ else (150, 200)
NOW = OBS_NOW  # 12:00 in New York: occupied
GOOD = GOOD_OBS


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory):
    """The SB3 agent and the bundle folder made from it. `make mutation` sets
    THERMOPILOT_TEST_CACHE, so the bundle is made once (by the unmutated code, in mutmut's
    first run) and every mutant of the shield is tested against that same bundle."""
    from stable_baselines3 import SAC

    cache = os.environ.get("THERMOPILOT_TEST_CACHE")
    kept = Path(cache) / "deploy_bundle" if cache else None
    if kept is not None and (kept / "agent.zip").is_file():
        return SAC.load(kept / "agent.zip", device="cpu"), kept / "current"
    site, _, _, data, bundles = zone(members=1)
    agent, _ = make_agent(
        EnvSource(data, bundles),
        SacConfig(num_envs=4, learning_starts=64, batch_size=64, hidden=32),
    )
    agent.learn(256)
    folder = (kept or tmp_path_factory.mktemp("bundle")) / "current"
    made = make_bundle(agent, site, {"note": "test"}, folder)
    assert made["onnx_max_abs_diff"] < 1e-5  # ONNX == torch on random observations
    if kept is not None:
        agent.save(kept / "agent.zip")
    return agent, folder


@pytest.fixture(scope="module")
def bundle_dir(made) -> Path:
    return made[1]


@pytest.fixture
def controller(bundle_dir: Path) -> DeployedController:
    return load_controller(bundle_dir)


def test_a_good_observation_is_decided_by_the_policy(controller: DeployedController) -> None:
    out = controller.act(GOOD, now=NOW)
    assert out["decided_by"] == "policy" and out["reasons"] == []
    assert out["supply_airflow_unit"] == "cfm" and out["supply_temp_unit"] == "degF"
    assert out["supply_airflow"] == pytest.approx(out["supply_airflow_m3s"] / 0.00047194745)
    assert out["supply_temp"] == pytest.approx(out["supply_temp_c"] * 9 / 5 + 32)


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"zone_temp": float("nan")}, "zone_temp: not finite"),
        ({"outdoor_temp": float("inf")}, "outdoor_temp: not finite"),
        ({"solar": "sunny"}, "solar: not a number"),
        ({"zone_temp": 400.0}, "zone_temp: 400 degF outside the plausible range"),
        ({"timestamp": "2025-07-15T10:00:00"}, "timestamp: stale"),
        ({"timestamp": "2025-07-15T14:00:00"}, "timestamp: 120 min in the future"),
        ({"timestamp": "yesterday"}, "timestamp: expected an ISO 8601 time"),
    ],
)
def test_bad_inputs_fall_back_and_say_which(controller: DeployedController, change, named) -> None:
    out = controller.act(GOOD | change, now=NOW)
    assert out["decided_by"] == "fallback"
    assert any(r.startswith(named) for r in out["reasons"]), out["reasons"]


def test_a_missing_key_is_named(controller: DeployedController) -> None:
    obs = {k: v for k, v in GOOD.items() if k != "occupancy"}
    assert controller.act(obs, now=NOW)["reasons"] == ["occupancy: missing"]


def test_a_policy_error_falls_back(controller: DeployedController, monkeypatch) -> None:
    class Broken:
        def run(self, *a, **k):
            raise RuntimeError("onnx session died")

    monkeypatch.setattr(controller, "session", Broken())
    out = controller.act(GOOD, now=NOW)
    assert out["decided_by"] == "fallback" and out["reasons"][0].startswith("policy: RuntimeError")


values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.text(max_size=5),
    st.none(),
    st.lists(st.integers(), max_size=2),
)
observations = st.dictionaries(
    st.sampled_from(["zone_temp", "outdoor_temp", "solar", "occupancy", "timestamp", "junk"]),
    values,
)


@settings(
    max_examples=EXAMPLES[0],
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(observations, st.booleans())
def test_any_observation_gives_bounded_actions_and_names_the_path(
    controller, obs, mix_good
) -> None:
    obs = (GOOD | obs) if mix_good else obs
    out = controller.act(obs, now=NOW)
    lim = controller.limits
    assert out["decided_by"] in ("policy", "comfort_guard", "fallback")
    assert out["decided_by"] == "policy" or out["reasons"]  # a fallback or guard says why
    q, q_out, t = out["supply_airflow_m3s"], out["outdoor_airflow_m3s"], out["supply_temp_c"]
    assert all(math.isfinite(v) for v in (q, q_out, t))
    assert lim.supply_airflow_min_occupied_m3s <= q <= lim.supply_airflow_max_m3s  # occupied
    assert 0.0 <= q_out <= q + 1e-12
    assert lim.supply_temp_min_c <= t <= lim.supply_temp_max_c


# --- the shield by day and by night, against its two deciders -----------------------------

clock = st.datetimes(min_value=dt.datetime(2025, 1, 1), max_value=dt.datetime(2025, 12, 31)).map(
    lambda t: t.replace(tzinfo=dt.UTC)
)


@settings(
    max_examples=EXAMPLES[1],
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(observations, st.booleans(), clock)
def test_the_clip_holds_day_and_night_and_nothing_is_an_internal_error(
    controller, obs, mix_good, now
) -> None:
    """Every drawn observation at any hour: the clip for that local hour holds (no minimum
    airflow or outdoor air at night, both while occupied), and no input reaches the
    catch-all: a crash of the shield on some input would read "internal error"."""
    stamp = now.astimezone(controller.tz).replace(tzinfo=None).isoformat()
    good = GOOD | {"timestamp": stamp}
    out = controller.act((good | obs) if mix_good else obs, now=now)
    assert not any(r.startswith("internal error") for r in out["reasons"]), out["reasons"]
    lim, hour = controller.limits, local_hour(now.astimezone(controller.tz))
    occupied = bool(occupied_array(np.array([hour]), controller.comfort)[0])
    q, q_out, t = out["supply_airflow_m3s"], out["outdoor_airflow_m3s"], out["supply_temp_c"]
    q_min = lim.supply_airflow_min_occupied_m3s if occupied else 0.0
    assert q_min <= q <= lim.supply_airflow_max_m3s
    assert q_out <= q + 1e-12
    assert q_out >= (min(lim.min_outdoor_airflow_m3s, q) if occupied else 0.0) - 1e-12
    assert lim.supply_temp_min_c <= t <= lim.supply_temp_max_c


def _site_obs(controller: DeployedController, obs: dict, now: dt.datetime) -> SiteObservation:
    units = controller.units
    return SiteObservation(
        local_time=now.astimezone(controller.tz),
        zone_temp_c=float(to_si(np.array(obs["zone_temp"]), units["zone_temp"])),
        outdoor_temp_c=float(to_si(np.array(obs["outdoor_temp"]), units["outdoor_temp"])),
        solar_w_m2=float(obs["solar"]),
        occupancy=int(obs["occupancy"]),
    )


def _clipped(raw, controller: DeployedController, obs: SiteObservation) -> tuple:
    """The site's clip and the coil deadband, worked out from their definitions."""
    lim = controller.limits
    occupied = bool(occupied_array(np.array([local_hour(obs.local_time)]), controller.comfort)[0])
    q = min(
        max(raw[0], lim.supply_airflow_min_occupied_m3s if occupied else 0.0),
        lim.supply_airflow_max_m3s,
    )
    q_out = min(max(raw[1], lim.min_outdoor_airflow_m3s if occupied else 0.0), q)
    t = min(max(raw[2], lim.supply_temp_min_c), lim.supply_temp_max_c)
    frac = q_out / q if q > 0 else 0.0
    mix = frac * obs.outdoor_temp_c + (1 - frac) * obs.zone_temp_c
    return q, q_out, (mix if abs(t - mix) < COIL_DEADBAND_K else t)


def _decision(out: dict) -> tuple:
    return out["supply_airflow_m3s"], out["outdoor_airflow_m3s"], out["supply_temp_c"]


@pytest.mark.parametrize("utc_hour", [16, 3])  # noon and 23:00 in New York
def test_the_fallback_is_guideline_36_on_the_same_input(bundle_dir: Path, utc_hour: int) -> None:
    """A stale timestamp sends every step to the fallback: its setpoints are those of a
    Guideline36Baseline fed the same observations in the same order, after the same clip."""
    controller = load_controller(bundle_dir)
    g36 = Guideline36Baseline(
        BaselineSettings(comfort=controller.comfort, limits=controller.limits)
    )
    for i, zone_f in enumerate([70.0, 74.0, 79.0, 82.0, 66.0]):
        now = dt.datetime(2025, 7, 15, utc_hour, tzinfo=dt.UTC) + dt.timedelta(minutes=15 * i)
        stale = (now - dt.timedelta(hours=2)).astimezone(controller.tz).replace(tzinfo=None)
        obs = GOOD | {"zone_temp": zone_f, "timestamp": stale.isoformat()}
        out = controller.act(obs, now=now)
        assert out["decided_by"] == "fallback" and out["reasons"][0].startswith("timestamp: stale")
        site = _site_obs(controller, obs, stale.replace(tzinfo=controller.tz))
        fb = g36.act(site)
        want = _clipped(
            (fb.supply_airflow_m3s, fb.outdoor_airflow_m3s, fb.supply_temp_c), controller, site
        )
        assert _decision(out) == pytest.approx(want, abs=1e-6)


@pytest.mark.parametrize("utc_hour", [16, 3])
def test_act_is_sb3s_predict_on_valid_observations(made, utc_hour: int) -> None:
    """On valid inputs the bundle's ONNX policy decides what SB3's deterministic predict
    decides on the same observation vector (with the previous action it keeps)."""
    agent, folder = made
    controller = load_controller(folder)
    prev = np.zeros(agent_io.N_ACTIONS)
    for i, zone_f in enumerate([70.0, 74.0, 79.0, 82.0]):
        now = dt.datetime(2025, 7, 15, utc_hour, tzinfo=dt.UTC) + dt.timedelta(minutes=15 * i)
        stamp = now.astimezone(controller.tz).replace(tzinfo=None).isoformat()
        obs = GOOD | {"zone_temp": zone_f, "timestamp": stamp}
        out = controller.act(obs, now=now)
        site = _site_obs(controller, obs, now)
        hour = local_hour(site.local_time)
        vec = agent_io.observation(
            site.zone_temp_c,
            site.outdoor_temp_c,
            site.solar_w_m2,
            site.occupancy,
            hour,
            prev,
            controller.comfort,
        )
        a, _ = agent.predict(vec, deterministic=True)
        a = np.clip(np.asarray(a, float).reshape(-1), -1, 1)
        # the comfort guard, as the bundle's spec sets it: the rules' action near a bound
        a, why = guard(
            a,
            vec,
            hour,
            site.zone_temp_c,
            site.outdoor_temp_c,
            controller.comfort,
            controller.limits,
            controller.guard_band_k,
        )
        assert out["decided_by"] == ("policy" if why is None else "comfort_guard"), out
        assert out["reasons"] == ([] if why is None else [f"comfort guard: {why}"])
        want = setpoints(
            a, hour, controller.comfort, controller.limits, site.zone_temp_c, site.outdoor_temp_c
        )
        got = (want.supply_airflow_m3s, want.outdoor_airflow_m3s, want.supply_temp_c)
        assert _decision(out) == pytest.approx(got, abs=1e-4)  # float32 ONNX vs torch
        # `clipped`: what the action asked for, at this hour's occupancy, against what runs
        occupied = occupied_array(np.array([hour]), controller.comfort)
        asked = agent_io.to_setpoints(
            a, controller.limits, site.zone_temp_c, site.outdoor_temp_c, occupied
        )
        cut = any(abs(float(x[0]) - y) > 1e-4 for x, y in zip(asked, got, strict=True))
        if cut or not any(abs(float(x[0]) - y) > 1e-12 for x, y in zip(asked, got, strict=True)):
            assert out["clipped"] == cut, (asked, got)  # ONNX's float32 aside
        prev = a


def test_a_changed_file_fails_the_checksum(bundle_dir: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(bundle_dir, copy)
    spec = json.loads((copy / "bundle.json").read_text())
    spec["actuators"]["supply_airflow_max_m3s"] = 5.0  # a tampered bound
    (copy / "bundle.json").write_text(json.dumps(spec))
    with pytest.raises(BundleError, match="bundle.json: checksum mismatch"):
        load_controller(copy)


def test_loading_and_acting_import_no_training_stack(bundle_dir: Path) -> None:
    code = (
        "import sys, datetime as dt, json; from pipeline.deploy.runtime import load_controller; "
        f"c = load_controller({str(bundle_dir)!r}); "
        f"c.act({GOOD!r}, now=dt.datetime(2025, 7, 15, 16, 0, tzinfo=dt.timezone.utc)); "
        "print(json.dumps(sorted(m for m in ('torch', 'stable_baselines3', 'dagster', 'mlflow') "
        "if m in sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []


def test_cli_act_prints_the_decision(bundle_dir: Path, capsys) -> None:
    from pipeline.cli import main

    rc = main(
        ["act", "--bundle", str(bundle_dir), "--obs", json.dumps(GOOD), "--now", NOW.isoformat()]
    )
    assert rc == 0 and json.loads(capsys.readouterr().out)["decided_by"] == "policy"


def test_an_internal_error_gives_the_safe_action_and_says_so(bundle_dir: Path, monkeypatch) -> None:
    """The catch-all (no valid input reaches it, see above): the least occupied airflow, the
    minimum outdoor air within it, supply at the occupied low bound inside the supply range."""
    controller = load_controller(bundle_dir)

    def broken(*a, **k):
        raise RuntimeError("boom")

    monkeypatch.setattr(controller, "_read", broken)
    out = controller.act(GOOD, now=NOW)
    lim, c = controller.limits, controller.comfort
    assert out["decided_by"] == "fallback" and out["clipped"] is True
    assert out["reasons"] == ["internal error: RuntimeError: boom"]
    assert out["supply_airflow_m3s"] == lim.supply_airflow_min_occupied_m3s
    assert out["outdoor_airflow_m3s"] == min(
        lim.min_outdoor_airflow_m3s, lim.supply_airflow_min_occupied_m3s
    )
    assert out["supply_temp_c"] == min(
        max(c.occupied_low_c, lim.supply_temp_min_c), lim.supply_temp_max_c
    )


class _Session:
    """A stand-in ONNX session returning a fixed output (the real one is tested above); it
    keeps the observation vectors it was given."""

    def __init__(self, out=None, error: Exception | None = None) -> None:
        self.out, self.error, self.seen = out, error, []

    def run(self, _names, feeds):
        self.seen.append(np.asarray(next(iter(feeds.values()))).reshape(-1))
        if self.error is not None:
            raise self.error
        return [np.asarray(self.out, dtype=np.float32)]


@pytest.mark.parametrize(
    ("session", "reason"),
    [
        (
            _Session(error=RuntimeError("onnx session died")),
            "policy: RuntimeError: onnx session died",
        ),
        (_Session(error=RuntimeError()), "policy: RuntimeError: "),
        (
            _Session([[0.1, 0.2]]),
            "policy: unusable output [0.10000000149011612, 0.20000000298023224]",
        ),
        (_Session([[np.nan, 0.0, 0.0]]), "policy: unusable output [nan, 0.0, 0.0]"),
    ],
)
def test_a_policy_that_fails_or_gives_nonsense_falls_back_with_its_reason(
    bundle_dir: Path, session, reason: str
) -> None:
    controller = load_controller(bundle_dir)
    controller.session = session
    out = controller.act(GOOD, now=NOW)
    assert out["decided_by"] == "fallback" and out["reasons"] == [reason]


def test_a_policy_output_beyond_its_range_is_clipped_to_it(bundle_dir: Path) -> None:
    """[-1, 1] is the action space: an output of (3, -3, 0.5) acts as (1, -1, 0.5)."""
    controller = load_controller(bundle_dir)
    controller.session = _Session([[3.0, -3.0, 0.5]])
    out = controller.act(GOOD, now=NOW)
    site = _site_obs(controller, GOOD, NOW)
    hour = local_hour(site.local_time)
    want = setpoints(np.array([1.0, -1.0, 0.5]), hour, controller.comfort, controller.limits,
                     site.zone_temp_c, site.outdoor_temp_c)  # fmt: skip
    assert out["decided_by"] == "policy"
    assert _decision(out) == pytest.approx(
        (want.supply_airflow_m3s, want.outdoor_airflow_m3s, want.supply_temp_c), abs=1e-9
    )
    assert controller.prev.tolist() == [1.0, -1.0, 0.5]


@pytest.mark.parametrize(
    ("stamp", "decided", "reason"),
    [
        ("2025-07-15T11:45:00", "policy", None),  # exactly one step old: still fresh
        ("2025-07-15T11:44:00", "fallback", "timestamp: stale (16 min old"),
        ("2025-07-15T12:01:00", "policy", None),  # a minute ahead: clocks drift that much
        ("2025-07-15T12:01:30", "fallback", "timestamp: 2 min in the future"),
        ("2025-07-15T15:55:00+00:00", "policy", None),  # an offset is kept: 11:55 in New York
        ("2025-07-15T15:55:00", "fallback", "timestamp: 235 min in the future"),  # naive: local
    ],
)
def test_the_timestamp_rule_at_its_edges(bundle_dir: Path, stamp, decided, reason) -> None:
    controller = load_controller(bundle_dir)
    out = controller.act(GOOD | {"timestamp": stamp}, now=NOW)
    assert out["decided_by"] == decided, out["reasons"]
    assert (out["reasons"] == []) if reason is None else out["reasons"][0].startswith(reason)


def test_plausible_ranges_include_their_ends(bundle_dir: Path) -> None:
    controller = load_controller(bundle_dir)  # zone_temp 0..50 degC = 32..122 degF
    for zone_f in (32.0, 122.0):  # far outside the comfort bounds: the guard may condition
        out = controller.act(GOOD | {"zone_temp": zone_f}, now=NOW)
        assert out["decided_by"] in ("policy", "comfort_guard"), out["reasons"]
    assert controller.act(GOOD | {"zone_temp": 122.1}, now=NOW)["decided_by"] == "fallback"


def test_a_failed_input_uses_its_last_good_value_else_a_safe_one(bundle_dir: Path) -> None:
    """The fallback acts on a failed input's last good value, or (none yet) the middle of the
    occupied band, no sun and nobody in: what a Guideline36Baseline fed the same gets."""
    controller = load_controller(bundle_dir)
    g36 = Guideline36Baseline(
        BaselineSettings(comfort=controller.comfort, limits=controller.limits)
    )
    c = controller.comfort
    mid = (c.occupied_low_c + c.occupied_high_c) / 2
    first = controller.act({"timestamp": "2025-07-15T11:55:00"}, now=NOW)
    assert first["decided_by"] == "fallback" and len(first["reasons"]) == 4
    local = NOW.astimezone(controller.tz).replace(hour=11, minute=55)
    fb = g36.act(SiteObservation(local, mid, mid, 0.0, 0))
    site = SiteObservation(local, mid, mid, 0.0, 0)
    want = _clipped(
        (fb.supply_airflow_m3s, fb.outdoor_airflow_m3s, fb.supply_temp_c), controller, site
    )
    assert _decision(first) == pytest.approx(want, abs=1e-6)
    controller.act(GOOD, now=NOW)  # every input good: they become the last good values
    later = controller.act(GOOD | {"zone_temp": "n/a"}, now=NOW)
    assert later["decided_by"] == "fallback"
    assert controller.last_good["zone_temp"] == pytest.approx((74.0 - 32) * 5 / 9)


def test_a_list_is_not_an_observation_and_negative_sun_is_none(bundle_dir: Path) -> None:
    controller = load_controller(bundle_dir)
    out = controller.act([1, 2, 3], now=NOW)
    assert out["reasons"][0] == "observation: expected a mapping of roles, got list"
    session = _Session([[0.0, 0.0, 0.0]])
    controller.session = session
    assert controller.act(GOOD | {"solar": -3.0}, now=NOW)["decided_by"] == "policy"
    solar = agent_io.OBS_NAMES.index("solar")
    assert session.seen[-1][solar] == 0.0  # clamped at 0 W/m2 before the policy sees it


def test_the_registered_pyfunc_has_its_signature_and_decides_like_act(
    bundle_dir: Path, isolated_state
) -> None:
    """The controller as MLflow users load it: the version's signature names every input role
    and every output, the experiment is a classic one (not MLflow 3's GenAI view), and the
    pyfunc's predict gives what `act` gives on the same observation."""
    from pipeline.deploy import registry
    from pipeline.tracking import EXPERIMENT_KIND, configure_mlflow

    mlflow = configure_mlflow()
    exp = mlflow.get_experiment_by_name("thermopilot")
    assert all(exp.tags.get(k) == v for k, v in EXPERIMENT_KIND.items())
    with mlflow.start_run():
        version = registry.register_controller(
            mlflow, bundle_dir, "sig-site-controller", {}, site="sig-site"
        )
    uri = f"models:/sig-site-controller/{version}"
    info = mlflow.models.get_model_info(uri)
    assert info.signature.inputs.input_names() == [
        "zone_temp",
        "outdoor_temp",
        "solar",
        "occupancy",
        "timestamp",
    ]
    assert "decided_by" in info.signature.outputs.input_names()
    model = mlflow.pyfunc.load_model(uri)
    now = dt.datetime.now(dt.UTC).replace(microsecond=0)
    stamp = now.astimezone(load_controller(bundle_dir).tz).replace(tzinfo=None).isoformat()
    obs = {k: float(v) for k, v in GOOD.items() if k != "timestamp"} | {"timestamp": stamp}
    got = model.predict(pd.DataFrame([obs]))
    want = load_controller(bundle_dir).act(obs)
    assert got["decided_by"].iloc[0] == want["decided_by"] != "fallback"
    assert got["supply_temp_c"].iloc[0] == pytest.approx(want["supply_temp_c"])


def test_a_failed_input_uses_its_last_good_reading(bundle_dir: Path) -> None:
    """A zone temperature that fails after a good one: the fallback decides on the last good
    reading (a hot zone: cooling), not on the mid-band stand-in kept for a first failure."""
    controller = load_controller(bundle_dir)
    hot = GOOD | {"zone_temp": 80.0}
    controller.act(hot, now=NOW)
    out = controller.act(GOOD | {"zone_temp": float("nan")}, now=NOW)
    assert out["decided_by"] == "fallback"
    g36 = Guideline36Baseline(
        BaselineSettings(comfort=controller.comfort, limits=controller.limits)
    )
    site = _site_obs(controller, hot, NOW)
    g36.act(site)  # the same two steps, in order (the PI loops have state)
    fb = g36.act(site)
    want = _clipped(
        (fb.supply_airflow_m3s, fb.outdoor_airflow_m3s, fb.supply_temp_c), controller, site
    )
    assert _decision(out) == pytest.approx(want, abs=1e-6)
    assert out["supply_airflow_m3s"] > controller.limits.supply_airflow_min_occupied_m3s


def test_a_naive_clock_is_the_sites_wall_clock(bundle_dir: Path) -> None:
    """`now` without a zone is read in the bundle's time zone: 12:00 naive is 12:00 in New
    York, where the observation of 11:55 is fresh, so the policy decides."""
    controller = load_controller(bundle_dir)
    out = controller.act(GOOD, now=dt.datetime(2025, 7, 15, 12, 0))
    assert out["decided_by"] in ("policy", "comfort_guard") and not any(
        r.startswith(("timestamp", "internal")) for r in out["reasons"]
    ), out["reasons"]


def test_after_a_fallback_the_previous_action_is_the_fallbacks_setpoints(
    bundle_dir: Path,
) -> None:
    """The previous action the policy sees next is the fallback's setpoints read back as an
    action at the hour's occupancy."""
    controller = load_controller(bundle_dir)
    stale = GOOD | {"timestamp": "2025-07-15T09:00:00"}
    out = controller.act(stale, now=NOW)
    assert out["decided_by"] == "fallback"
    site = _site_obs(controller, stale, dt.datetime(2025, 7, 15, 13, 0, tzinfo=dt.UTC))
    g36 = Guideline36Baseline(
        BaselineSettings(comfort=controller.comfort, limits=controller.limits)
    )
    fb = g36.act(site)
    raw = [(fb.supply_airflow_m3s, fb.outdoor_airflow_m3s, fb.supply_temp_c)]
    occupied = occupied_array(np.array([local_hour(site.local_time)]), controller.comfort)
    assert bool(occupied[0])
    want = agent_io.from_setpoints(
        raw, controller.limits, site.zone_temp_c, site.outdoor_temp_c, occupied
    )[0]
    assert np.allclose(controller.prev, np.clip(want, -1, 1), atol=1e-9)

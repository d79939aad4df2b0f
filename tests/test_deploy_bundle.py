"""The controller bundle: ONNX equals torch, loading imports no training stack, a changed file
fails its checksum, and the shield keeps every action inside the bounds whatever comes in."""

from __future__ import annotations

import datetime as dt
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.control.envs import EnvSource
from pipeline.control.sac import SacConfig, make_agent
from pipeline.deploy.bundle import make_bundle
from pipeline.deploy.runtime import BundleError, DeployedController, load_controller
from tests.control_fixtures import zone

NOW = dt.datetime(2025, 7, 15, 16, 0, tzinfo=dt.UTC)  # 12:00 in New York: occupied
GOOD = {
    "zone_temp": 74.0,
    "outdoor_temp": 88.0,
    "solar": 420.0,
    "occupancy": 3,
    "timestamp": "2025-07-15T11:55:00",
}


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    site, _, _, data, bundles = zone(members=1)
    agent, _ = make_agent(
        EnvSource(data, bundles),
        SacConfig(num_envs=4, learning_starts=64, batch_size=64, hidden=32),
    )
    agent.learn(256)
    folder = tmp_path_factory.mktemp("bundle") / "current"
    made = make_bundle(agent, site, {"note": "test"}, folder)
    assert made["onnx_max_abs_diff"] < 1e-5  # ONNX == torch on random observations
    return folder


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
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(observations, st.booleans())
def test_any_observation_gives_bounded_actions_and_names_the_path(
    controller, obs, mix_good
) -> None:
    obs = (GOOD | obs) if mix_good else obs
    out = controller.act(obs, now=NOW)
    lim = controller.limits
    assert out["decided_by"] in ("policy", "fallback")
    assert out["decided_by"] == "policy" or out["reasons"]  # a fallback always says why
    q, q_out, t = out["supply_airflow_m3s"], out["outdoor_airflow_m3s"], out["supply_temp_c"]
    assert all(math.isfinite(v) for v in (q, q_out, t))
    assert lim.supply_airflow_min_occupied_m3s <= q <= lim.supply_airflow_max_m3s  # occupied
    assert 0.0 <= q_out <= q + 1e-12
    assert lim.supply_temp_min_c <= t <= lim.supply_temp_max_c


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

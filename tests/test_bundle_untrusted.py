"""The bundle as untrusted input (issue 22, family 6). SHA256SUMS is a checksum, not a
signature: whoever can write the folder can rewrite it. So every value the runtime reads is
validated, and a bundle with bad content refuses to load with one line; whatever loads, `act`
returns finite setpoints inside the bundle's bounds."""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from pipeline.deploy.bundle import write_checksums
from pipeline.deploy.runtime import BundleError, load_controller
from tests.control_fixtures import small_bundle
from tests.observations import GOOD_OBS, OBS_NOW

NOW = OBS_NOW  # 12:00 in New York: occupied
GOOD = GOOD_OBS


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return small_bundle(tmp_path_factory.mktemp("b") / "current")


def _copy(bundle: Path, tmp: Path, change=None, resum: bool = True) -> Path:
    """A copy of the bundle with bundle.json changed, its SHA256SUMS rewritten to match (as
    anyone who can write the folder can)."""
    out = tmp / "copy"
    shutil.copytree(bundle, out)
    if change is not None:
        spec = json.loads((out / "bundle.json").read_text())
        change(spec)
        (out / "bundle.json").write_text(json.dumps(spec))
    if resum:
        (out / "SHA256SUMS").unlink()
        write_checksums(out)
    return out


def _set(path: str, value):
    def change(spec: dict) -> None:
        *parents, key = path.split(".")
        d = spec
        for k in parents:
            d = d[k]
        if value is KeyError:
            del d[key]
        else:
            d[key] = value

    return change


BAD = [
    ("actuators.supply_airflow_max_m3s", float("nan"), "actuators.supply_airflow_max_m3s"),
    ("actuators.supply_temp_max_c", float("inf"), "actuators.supply_temp_max_c"),
    ("actuators.min_outdoor_airflow_m3s", -0.1, "actuators.min_outdoor_airflow_m3s"),
    ("actuators.supply_temp_min_c", 40.0, "supply_temp_min_c must be below supply_temp_max_c"),
    ("comfort.occupied_low_c", 30.0, "occupied_low_c must be below occupied_high_c"),
    ("comfort.occupied_end_hour", "18", "comfort.occupied_end_hour"),
    ("timezone", "America", "timezone: 'America' is not an IANA time zone"),
    ("timezone", 5, "timezone: 5 is not an IANA time zone"),
    ("units.zone_temp", "kelvins", "units.zone_temp: unknown unit 'kelvins'"),
    ("plausible_ranges.zone_temp", [50, 0], "plausible_ranges.zone_temp: expected [low, high]"),
    ("plausible_ranges.solar", [0, float("inf")], "plausible_ranges.solar"),
    ("policy", "../policy.onnx", "policy: '../policy.onnx' is not a file name"),
    ("policy", "", "policy: '' is not a file name of the bundle"),
    ("policy", ".", "policy: '.' is not a file name of the bundle"),
    ("policy", "..", "policy: '..' is not a file name of the bundle"),
    ("units", ["degF"], "units and plausible_ranges must be objects"),
    ("plausible_ranges", "wide", "units and plausible_ranges must be objects"),
    ("actuators", KeyError, "missing key(s) actuators"),
    ("comfort_guard_k", -0.1, "comfort_guard_k: expected a number of K in [0, 2], got -0.1"),
    ("comfort_guard_k", float("nan"), "comfort_guard_k: expected a number of K in [0, 2]"),
    ("comfort_guard_k", "0.2", "comfort_guard_k: expected a number of K in [0, 2], got '0.2'"),
    ("comfort_guard_k", True, "comfort_guard_k: expected a number of K in [0, 2], got True"),
    ("comfort_guard_k", 2.5, "comfort_guard_k: expected a number of K in [0, 2], got 2.5"),
    ("residual_scale", -0.1, "residual_scale: expected a number in [0, 2], got -0.1"),
    ("residual_scale", float("inf"), "residual_scale: expected a number in [0, 2], got inf"),
    ("residual_scale", "0.3", "residual_scale: expected a number in [0, 2], got '0.3'"),
    ("residual_scale", False, "residual_scale: expected a number in [0, 2], got False"),
    ("residual_scale", 2.0001, "residual_scale: expected a number in [0, 2], got 2.0001"),
    # the settings of the rules a residual is on (its teacher's), each in its range
    (
        "rules",
        {"coast_minutes": -1.0},
        "rules.coast_minutes: expected a number in [0, 240], got -1.0",
    ),
    ("rules", {"heat_above_low_k": 0.0}, "rules.heat_above_low_k: expected a number in [0.01, 5]"),
    (
        "rules",
        {"cool_margin_k": True},
        "rules.cool_margin_k: expected a number in [0, 2], got True",
    ),
    ("rules", {"cool_margin_k": float("nan")}, "rules.cool_margin_k: expected a number in [0, 2]"),
    (
        "rules",
        {"prestart_hours": "1"},
        "rules.prestart_hours: expected a number in [0, 12], got '1'",
    ),
    ("rules", {"magic": 1.0}, "rules.magic: not a setting of the rules (cool_margin_k, "),
    ("rules", [0.1], "rules: expected an object of settings, got [0.1]"),
    # strict: a number written as text is refused, in the actuators as in the comfort table
    ("actuators.supply_temp_max_c", "32", "actuators.supply_temp_max_c: Input should be a valid"),
    # a rule across fields has no field of its own: it is named as the table's value
    ("actuators.supply_temp_min_c", 40.0, "actuators.value: Value error, supply_temp_min_c"),
]


@pytest.mark.parametrize(("key", "value", "named"), BAD, ids=[b[0] + "=" + repr(b[1]) for b in BAD])
def test_bad_content_refuses_to_load_in_one_line(bundle, tmp_path, key, value, named) -> None:
    with pytest.raises(BundleError) as e:
        load_controller(_copy(bundle, tmp_path, _set(key, value)))
    assert named in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_every_missing_key_is_named_and_the_bounds_end_values_load(bundle, tmp_path) -> None:
    def drop_two(spec: dict) -> None:
        del spec["actuators"], spec["units"]

    with pytest.raises(BundleError, match=r"missing key\(s\) actuators, units$"):
        load_controller(_copy(bundle, tmp_path / "a", drop_two))
    both = _copy(bundle, tmp_path / "b", lambda s: s.update(comfort_guard_k=2.0, residual_scale=2))
    loaded = load_controller(both)  # [0, 2] holds its ends
    assert (loaded.guard_band_k, loaded.residual_scale) == (2.0, 2.0)


@pytest.mark.parametrize("end", [0, 1])
def test_rules_at_the_ends_of_their_ranges_load_and_are_used(bundle, tmp_path, end) -> None:
    from pipeline.hvac.prior_policy import SETTING_RANGES, PriorSettings

    rules = {k: float(r[end]) for k, r in SETTING_RANGES.items()}
    controller = load_controller(_copy(bundle, tmp_path, _set("rules", rules)))
    assert controller.rules == PriorSettings(**rules)


def test_the_fallback_runs_with_the_bundles_own_bounds(bundle, tmp_path) -> None:
    """A bundle whose comfort band and actuators differ from the defaults: its fallback is
    Guideline 36 with those, not with the defaults."""
    import datetime as dt

    from pipeline.hvac.ahu import SiteObservation
    from pipeline.hvac.baseline import BaselineSettings, Guideline36Baseline
    from pipeline.site.config import Actuators, Comfort

    def change(spec: dict) -> None:
        spec["comfort"].update(occupied_low_c=22.5, occupied_high_c=25.0)
        spec["actuators"].update(supply_airflow_max_m3s=0.2, supply_airflow_min_occupied_m3s=0.05)

    c = load_controller(_copy(bundle, tmp_path, change))
    comfort, limits = Comfort(**c.spec["comfort"]), Actuators(**c.spec["actuators"])
    assert comfort != Comfort() and limits != Actuators()
    g36 = Guideline36Baseline(BaselineSettings(comfort=comfort, limits=limits))
    stale = dt.datetime(2025, 7, 15, 10, 0)  # two hours before NOW in New York: stale
    for zone_f in (70.0, 75.0, 77.0, 79.0):
        out = c.act(GOOD | {"zone_temp": zone_f, "timestamp": stale.isoformat()}, now=NOW)
        assert out["decided_by"] == "fallback"
        zone_c = (zone_f - 32.0) / 1.8
        obs = SiteObservation(
            stale.replace(tzinfo=c.tz), zone_c, (GOOD["outdoor_temp"] - 32.0) / 1.8, 420.0, 3
        )
        fb = g36.act(obs)
        assert out["supply_airflow_m3s"] == pytest.approx(fb.supply_airflow_m3s, abs=1e-9)
        assert out["supply_temp_c"] == pytest.approx(fb.supply_temp_c, abs=1e-9)


def test_a_bundle_without_the_guard_key_loads_with_the_guard_off(bundle, tmp_path) -> None:
    """Bundles made before the comfort guard carry no `comfort_guard_k`: 0, the guard off."""
    from pipeline.site.config import load_site
    from tests.control_fixtures import SITE_FILE

    assert load_controller(bundle).guard_band_k == load_site(SITE_FILE).control.comfort_guard_k > 0
    older = load_controller(_copy(bundle, tmp_path, _set("comfort_guard_k", KeyError)))
    assert older.guard_band_k == 0.0
    absolute = load_controller(_copy(bundle, tmp_path / "r", _set("residual_scale", KeyError)))
    assert absolute.residual_scale == 0.0  # nor a residual: the policy's own action


def test_a_list_for_bundle_json_and_a_corrupt_policy_refuse(bundle, tmp_path) -> None:
    text = _copy(bundle, tmp_path / "t", resum=False)
    (text / "bundle.json").write_text('{"policy": "policy.onnx",')
    (text / "SHA256SUMS").unlink()
    write_checksums(text)
    with pytest.raises(BundleError, match=r"bundle\.json: not JSON \(Expecting"):
        load_controller(text)
    out = _copy(bundle, tmp_path, resum=False)
    (out / "bundle.json").write_text("[1, 2]")
    (out / "SHA256SUMS").unlink()
    write_checksums(out)
    with pytest.raises(BundleError, match="expected an object of keys, got list"):
        load_controller(out)
    out2 = _copy(bundle, tmp_path / "2", resum=False)
    (out2 / "policy.onnx").write_bytes(b"\x08\x07garbage" * 10)
    (out2 / "SHA256SUMS").unlink()
    write_checksums(out2)
    with pytest.raises(BundleError, match="policy.onnx: not a loadable ONNX model"):
        load_controller(out2)


def test_sha256sums_in_binary_form_or_with_blank_lines_loads(bundle, tmp_path) -> None:
    out = _copy(bundle, tmp_path, resum=False)
    lines = (out / "SHA256SUMS").read_text().splitlines()
    binary = [ln.replace("  ", " *", 1) for ln in lines]  # sha256sum -b
    (out / "SHA256SUMS").write_text("\n" + "\n\n".join(binary) + "\n\n")
    assert load_controller(out).act(GOOD, now=NOW)["decided_by"] == "policy"
    (out / "SHA256SUMS").write_text("not a checksum line\n")
    with pytest.raises(BundleError, match=r"SHA256SUMS, line 1: expected '<sha256>  <file name>'"):
        load_controller(out)


@pytest.mark.parametrize("what", ["fifo", "dev_zero"])
def test_special_files_in_a_bundle_refuse_at_once(bundle, tmp_path, what) -> None:
    out = _copy(bundle, tmp_path)
    (out / "policy.onnx").unlink()
    if what == "fifo":
        os.mkfifo(out / "policy.onnx")
    else:
        (out / "policy.onnx").symlink_to("/dev/zero")
    t0 = time.monotonic()
    with pytest.raises(BundleError, match="not a regular file"):
        load_controller(out)
    assert time.monotonic() - t0 < 5


@pytest.mark.parametrize("value", ["74", True, "8_8", [74], None, {"v": 74}])
def test_only_real_numbers_count(bundle, value) -> None:
    out = load_controller(bundle).act(GOOD | {"zone_temp": value}, now=NOW)
    assert out["decided_by"] == "fallback" and out["reasons"][0].startswith(
        "zone_temp: not a number"
    )


def test_cli_act_on_a_bad_bundle_is_one_line(bundle, tmp_path, capsys) -> None:
    from pipeline.cli import main

    bad = _copy(bundle, tmp_path, _set("actuators.supply_airflow_max_m3s", -1.0))
    rc = main(["act", "--bundle", str(bad), "--obs", json.dumps(GOOD), "--now", NOW.isoformat()])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "actuators.supply_airflow_max_m3s" in err[0]


def test_cli_act_obs_from_a_fifo_with_no_writer_ends(bundle, tmp_path, capsys) -> None:
    from pipeline.cli import main

    os.mkfifo(tmp_path / "obs")
    t0 = time.monotonic()
    rc = main(["act", "--bundle", str(bundle), "--obs", f"@{tmp_path / 'obs'}"])
    assert rc == 2 and time.monotonic() - t0 < 5  # an empty pipe is not JSON
    assert "--obs: not JSON" in capsys.readouterr().err


# --- schema fuzzing: >= 1,000 drawn bundle.json files ------------------------------------

NUMBERS = st.one_of(
    st.floats(0, 40),  # plausible values too, so that many drawn bundles load and act
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.sampled_from([0, 0.0, -0.0, 1e308, -1e-308]),
    st.text(max_size=4),
    st.booleans(),
    st.none(),
    st.lists(st.floats(), max_size=3),
)
KEYS = st.sampled_from(
    [
        "actuators.supply_airflow_min_occupied_m3s",
        "actuators.supply_airflow_max_m3s",
        "actuators.supply_temp_min_c",
        "actuators.supply_temp_max_c",
        "actuators.min_outdoor_airflow_m3s",
        "comfort.occupied_start_hour",
        "comfort.occupied_end_hour",
        "comfort.occupied_low_c",
        "comfort.occupied_high_c",
        "comfort.unoccupied_low_c",
        "comfort.unoccupied_high_c",
        "plausible_ranges.zone_temp",
        "plausible_ranges.outdoor_temp",
        "units.zone_temp",
        "units.supply_airflow",
        "timezone",
        "policy",
        "comfort_guard_k",
        "residual_scale",
    ]
)
OBS = st.fixed_dictionaries(
    {
        k: st.one_of(st.floats(-1e3, 1e3), st.just(GOOD[k]))
        for k in ("zone_temp", "outdoor_temp", "solar")
    }
)


@settings(
    max_examples=50 if "MUTANT_UNDER_TEST" in os.environ else 1000,  # make mutation: per mutant
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(st.lists(st.tuples(KEYS, NUMBERS), min_size=1, max_size=3), OBS)
def test_any_bundle_json_loads_safely_or_refuses(bundle, tmp_path_factory, changes, obs) -> None:
    """Drawn changes to bundle.json (SHA256SUMS rewritten to match): the load is refused with
    a BundleError, or every act output is finite and inside the bounds the bundle states."""
    tmp = tmp_path_factory.mktemp("fuzz")

    def change(spec: dict) -> None:
        for key, value in changes:
            _set(key, value)(spec)

    folder = _copy(bundle, tmp, change)
    try:
        controller = load_controller(folder)
    except BundleError as e:
        assert "\n" not in str(e)
        event("refused")
        shutil.rmtree(tmp)
        return
    event("loaded")
    lim = controller.limits
    out = controller.act(GOOD | obs, now=NOW)
    q, q_out, t = out["supply_airflow_m3s"], out["outdoor_airflow_m3s"], out["supply_temp_c"]
    assert all(math.isfinite(v) for v in (q, q_out, t))
    assert 0.0 <= q <= lim.supply_airflow_max_m3s and 0.0 <= q_out <= q + 1e-12
    assert lim.supply_temp_min_c <= t <= lim.supply_temp_max_c
    shutil.rmtree(tmp)


def test_read_file_holds_its_limit_to_the_byte_and_names_what_fails(tmp_path) -> None:
    from pipeline.deploy.runtime import read_file

    f = tmp_path / "f.json"
    f.write_bytes(b"x" * 100)
    assert read_file(f, limit=100) == b"x" * 100  # exactly the limit: read whole
    with pytest.raises(BundleError) as e:
        read_file(f, limit=99)
    assert str(e.value) == f"{f}: 100 bytes, more than a bundle file may hold (99)"
    with pytest.raises(BundleError) as e:
        read_file(tmp_path / "gone.json")
    assert str(e.value) == f"{tmp_path / 'gone.json'}: missing"
    with pytest.raises(BundleError) as e:
        read_file(f / "below")  # a file's name used as a folder: not a directory
    assert str(e.value) == f"{f / 'below'}: cannot be read (Not a directory)"


def test_a_bundle_without_output_units_answers_in_si(bundle, tmp_path) -> None:
    def drop(spec: dict) -> None:
        for role in ("supply_airflow", "outdoor_airflow", "supply_temp"):
            spec["units"].pop(role, None)

    out = load_controller(_copy(bundle, tmp_path, drop)).act(GOOD, now=NOW)
    assert (out["supply_airflow_unit"], out["supply_temp_unit"]) == ("m3/s", "degC")
    assert out["supply_airflow"] == out["supply_airflow_m3s"]

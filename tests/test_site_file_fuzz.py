"""The site file validated completely (issue 22, family 5): the cases the probe found, and a
fuzz that draws site files from the schema and mutates them. Every drawn file loads, or is
refused with one line naming the file and the key; no traceback."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from pipeline.paths import PROJECT_ROOT
from pipeline.site.config import SiteFileError, load_site

SITE = PROJECT_ROOT / "sites" / "virtual_office.toml"
BASE = tomllib.loads(SITE.read_text())


def _write(tmp: Path, doc: dict, name: str = "site.toml") -> Path:
    p = tmp / name
    p.write_bytes(tomli_w.dumps(doc).encode())
    return p


def _with(key: str, value) -> dict:
    doc = tomllib.loads(SITE.read_text())
    *parents, last = key.split(".")
    d = doc
    for k in parents:
        d = d.setdefault(k, {})
    d[last] = value
    return doc


CASES = [
    ("site.timezone", "America", "site.timezone: unknown time zone 'America'"),
    ("actuators.supply_airflow_max_m3s", float("inf"), "actuators.supply_airflow_max_m3s"),
    ("comfort.occupied_low_c", float("nan"), "comfort.occupied_low_c"),
    ("model.fit.lr", -0.01, "model.fit: lr must be in [0.0, 10.0], got -0.01"),
    ("model.fit.lr", float("nan"), "model.fit: lr must be a finite number, got nan"),
    ("model.fit.fe_hidden", 10**8, "model.fit: fe_hidden must be in [0, 4096], got 100000000"),
    ("model.fit.batch_size", -1, "model.fit: batch_size must be in [1, 1048576], got -1"),
    ("actuators.supply_temp_min_c", 40.0, "supply_temp_min_c must be below supply_temp_max_c"),
    ("trends.max_file_mb", 0, "trends.max_file_mb"),
]


@pytest.mark.parametrize(("key", "value", "named"), CASES, ids=[f"{c[0]}={c[1]!r}" for c in CASES])
def test_the_probes_cases_are_one_line_naming_the_key(tmp_path, key, value, named) -> None:
    p = _write(tmp_path, _with(key, value))
    with pytest.raises(SiteFileError) as e:
        load_site(p)
    msg = str(e.value)
    assert msg.startswith(str(p)) and named in msg and "\n" not in msg, msg


def test_regimes_with_an_offset_are_refused(tmp_path) -> None:
    text = SITE.read_text() + '\n[[regimes]]\nname = "late"\nstart = 2025-09-01T00:00:00+02:00\n'
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(SiteFileError, match=r"regimes\.\d\.start: .*has an offset"):
        load_site(tmp_path / "s.toml")


def test_not_utf8_a_directory_and_a_fifo_are_one_line(tmp_path) -> None:
    import os

    latin = tmp_path / "latin1.toml"
    latin.write_bytes(SITE.read_text().replace("virtual", "caf\u00e9").encode("latin-1"))
    with pytest.raises(SiteFileError, match=r"line \d+: not UTF-8 text"):
        load_site(latin)
    with pytest.raises(SiteFileError, match="is a directory"):
        load_site(tmp_path)
    os.mkfifo(tmp_path / "fifo.toml")
    with pytest.raises(SiteFileError, match="not a regular file"):
        load_site(tmp_path / "fifo.toml")


def _keys(doc: dict, at: str = "") -> list[str]:
    out = []
    for k, v in doc.items():
        path = f"{at}{k}"
        out += _keys(v, path + ".") if isinstance(v, dict) else [path]
    return out


KEYS = sorted(
    set(_keys(BASE))
    | {
        "model.fit.lr",
        "model.fit.epochs",
        "model.fit.alpha",
        "model.fit.thermal_mass",
        "model.fit.nonsense",
        "deploy.min_saving",
        "plant.cop_heating",
        "tariff.peak_start_hour",
        "drift.threshold_ratio",
        "control.max_violation_ch_per_day",
    }
)
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**63), 2**63 - 1),
    st.text(max_size=6),
    st.booleans(),
    st.lists(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.dates(),
    st.datetimes(),
)


@settings(
    max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(st.tuples(st.sampled_from(KEYS), VALUES), min_size=1, max_size=3), st.booleans())
def test_any_mutated_site_file_loads_or_is_one_line(tmp_path_factory, changes, drop) -> None:
    doc = tomllib.loads(SITE.read_text())
    for key, value in changes:
        *parents, last = key.split(".")
        d = doc
        for k in parents:
            d = d.setdefault(k, {}) if isinstance(d.get(k, {}), dict) else {}
        if drop and last in d:
            del d[last]
        else:
            d[last] = value
    p = _write(tmp_path_factory.mktemp("fuzz"), doc)
    try:
        load_site(p)
        event("loaded")
    except SiteFileError as e:
        msg = str(e)
        assert msg.startswith(f"{p}") and "\n" not in msg, msg
        event("refused")

"""Ingestion into DuckDB and the SQL models: resampling, gaps, derived load, idempotence."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import sqlmodels
from pipeline.cli import main
from pipeline.site.config import load_site
from pipeline.trends import ingest
from tests.conftest import SITES
from tests.trend_files import LONG_SITE, wide_frame, wide_site, write_site, write_wide


def _long_file(tmp_path: Path, rows: list[tuple[str, str, float]], name: str = "long.csv") -> Path:
    p = tmp_path / name
    pd.DataFrame(rows, columns=["timestamp", "point", "value"]).to_csv(p, index=False)
    return p


def _clean(tmp_path: Path, site_text: str, files: list[Path]) -> pd.DataFrame:
    site = load_site(write_site(tmp_path, site_text))
    with ingest.connect() as con:
        ingest.ingest_files(con, site, files)
        return ingest.build_clean(con, site)


def _const(
    t0: str, t1: str, point: str, value: float, every: str = "15min"
) -> list[tuple[str, str, float]]:
    return [(t.isoformat(), point, value) for t in pd.date_range(t0, t1, freq=every, tz="UTC")]


def test_time_weighted_mean_and_sample_and_hold(tmp_path: Path) -> None:
    base = (
        _const("2024-06-03 00:00", "2024-06-03 01:00", "OAT", 50.0)
        + _const("2024-06-03 00:00", "2024-06-03 01:00", "SOLAR", 0.0)
        + _const("2024-06-03 00:00", "2024-06-03 01:00", "AHU1.SA-F", 400.0)
        + _const("2024-06-03 00:00", "2024-06-03 01:00", "AHU1.SA-T", 55.0)
    )
    cov = [
        # zone temp, change-of-value: 68 °F for 5 min then 77 °F for 10 min in the first bin
        ("2024-06-03T00:00:00Z", "RM1.ZN-T", 68.0),
        ("2024-06-03T00:05:00Z", "RM1.ZN-T", 77.0),
        ("2024-06-03T00:40:00Z", "RM1.ZN-T", 68.0),
        # occupancy: 2 at 00:00, 5 from 00:10 -> sample-and-hold keeps 2 for the first bin
        ("2024-06-03T00:00:00Z", "RM1.OCC", 2),
        ("2024-06-03T00:10:00Z", "RM1.OCC", 5),
    ]
    df = _clean(tmp_path, LONG_SITE, [_long_file(tmp_path, base + cov)])
    first = df.iloc[0]
    expect_f = (68 * 5 + 77 * 10) / 15
    assert first["zone_temp_c"] == pytest.approx((expect_f - 32) * 5 / 9)
    assert df["occupancy"].iloc[:3].tolist() == [2, 5, 5]
    # the load follows from the air side: rho c_p Q (T_sup - T_zone)
    q = 400 * 0.00047194745
    expected = 1.2 * 1005 * q * ((55 - 32) * 5 / 9 - first["zone_temp_c"])
    assert first["hvac_load_w"] == pytest.approx(expected)
    # 00:30 bin: 77 °F held 10 min then 68 °F from 00:40
    assert df.iloc[2]["zone_temp_c"] == pytest.approx(((77 * 10 + 68 * 5) / 15 - 32) * 5 / 9)


def test_short_gaps_are_filled_and_flagged_long_gaps_left_open(tmp_path: Path) -> None:
    t = pd.date_range("2024-06-03", periods=40, freq="15min", tz="UTC")
    keep = np.ones(40, bool)
    keep[10:13] = False  # 45 min: filled
    keep[20:30] = False  # 150 min: longer than max_fill (60 min) and max_hold: left open
    rows = []
    for i, ti in enumerate(t):
        for point, v in [
            ("OAT", 50.0 + i),
            ("SOLAR", 0.0),
            ("AHU1.SA-F", 300.0),
            ("AHU1.SA-T", 55.0),
            ("RM1.OCC", 1),
        ]:
            rows.append((ti.isoformat(), point, v))
        if keep[i]:
            rows.append((ti.isoformat(), "RM1.ZN-T", 70.0 + i))
    df = _clean(tmp_path, LONG_SITE, [_long_file(tmp_path, rows)])
    assert len(df) == 40 and (df["ts_utc"].diff().dropna() == pd.Timedelta("15min")).all()
    # a sample holds for at most 60 min, so the first steps of a gap are still covered
    # by the last reading: analog holds up to max_hold, then the rest is a true gap.
    assert df["gap_flag"].iloc[:10].eq(0).all()
    assert df["gap_flag"].iloc[10:13].eq(0).all()  # the last reading at 09 holds 60 min
    long_gap = df.iloc[20:30]
    # the reading at step 19 holds to step 22; steps 23-29 (105 min) stay open
    assert long_gap["gap_flag"].tolist() == [0, 0, 0] + [2] * 7
    assert long_gap["zone_temp_c"].isna().sum() == 7
    assert df["gap_flag"].iloc[30:].eq(0).all()


def test_interpolation_of_a_short_gap(tmp_path: Path) -> None:
    site_text = LONG_SITE.replace("max_hold_minutes = 60", "max_hold_minutes = 15")
    t = pd.date_range("2024-06-03", periods=12, freq="15min", tz="UTC")
    rows = []
    for i, ti in enumerate(t):
        for point, v in [
            ("OAT", 50.0),
            ("SOLAR", 0.0),
            ("AHU1.SA-F", 300.0),
            ("AHU1.SA-T", 55.0),
            ("RM1.OCC", 1),
        ]:
            rows.append((ti.isoformat(), point, v))
        if i not in (4, 5, 6):
            rows.append((ti.isoformat(), "RM1.ZN-T", 32.0 + 9 / 5 * i))  # i °C
    df = _clean(tmp_path, site_text, [_long_file(tmp_path, rows)])
    assert df["gap_flag"].iloc[4:7].tolist() == [1, 1, 1]
    np.testing.assert_allclose(df["zone_temp_c"].to_numpy(), np.arange(12.0), atol=1e-9)


def test_reingesting_the_same_content_is_a_no_op(tmp_path: Path) -> None:
    site = load_site(wide_site(tmp_path))
    f1 = write_wide(tmp_path, wide_frame(), name="a.csv")
    f2 = write_wide(tmp_path, wide_frame(), name="copy_of_a.csv")
    with ingest.connect() as con:
        s1 = ingest.ingest_files(con, site, [f1])
        s2 = ingest.ingest_files(con, site, [f1, f2])
        n = con.execute("select count(*) from raw_trends").fetchone()[0]
        files = con.execute("select source_path, archived_path from raw_files").fetchall()
    assert s1.rows_kept == 96 and s2.rows_in == 0 and all(f.skipped for f in s2.files)
    assert n == 96 * 5 and len(files) == 1
    assert Path(files[0][1]).read_bytes() == f1.read_bytes()  # the raw file kept unchanged


def test_an_unreadable_file_writes_nothing(tmp_path: Path) -> None:
    site = load_site(wide_site(tmp_path))
    good = write_wide(tmp_path, wide_frame(), name="good.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("")
    with ingest.connect() as con:
        with pytest.raises(ValueError, match="bad.csv"):
            ingest.ingest_files(con, site, [good, bad])
        assert con.execute("select count(*) from raw_files").fetchone()[0] == 0


def test_sql_models_have_refs_lineage_and_versions() -> None:
    models = sqlmodels.load_models()
    assert sqlmodels.execution_order(models) == ["stg_trends", "trends_resampled", "trends_15min"]
    assert models["stg_trends"].refs == ("raw_trends", "site_points")
    assert models["trends_15min"].refs == ("trends_resampled",)
    assert len({m.code_version for m in models.values()}) == 3
    assert "{{" not in models["trends_15min"].rendered()


def test_cli_ingest_real_data(tmp_path: Path, link_csv: Path) -> None:
    out = tmp_path / "summary.json"
    assert (
        main(
            [
                "ingest",
                "--site",
                str(SITES / "link_office.toml"),
                str(link_csv),
                "--json",
                str(out),
            ]
        )
        == 0
    )
    summary = json.loads(out.read_text())
    assert summary["rows_in"] == 5088
    assert (
        summary["rows_kept"] + summary["rows_quarantined"] == 5088
        and summary["rows_quarantined"] == 0
    )
    assert summary["clean_rows"] == 5088
    clean = pd.read_parquet(summary["clean_parquet"])
    assert (clean["ts_utc"].diff().dropna() == pd.Timedelta("15min")).all()
    assert clean["zone_temp_c"].between(19.8, 30.1).all()  # 67.7-86.0 °F in °C
    assert clean["gap_flag"].eq(0).all()
    # local time of day: midnight New York at the first step
    assert clean["tod_sin"].iloc[0] == pytest.approx(0.0) and clean["tod_cos"].iloc[
        0
    ] == pytest.approx(1.0)


def test_cli_ingest_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    site = wide_site(tmp_path)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert main(["ingest", "--site", str(site), str(empty)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "empty.csv" in err[0]
    assert main(["ingest", "--site", str(tmp_path / "nope.toml"), str(empty)]) == 2
    good = write_wide(tmp_path, wide_frame())
    assert main(["ingest", "--site", str(site), str(good)]) == 0


def test_declared_and_recorded_regimes_label_the_clean_table(tmp_path: Path) -> None:
    from pipeline.trends import regimes

    site_file = wide_site(tmp_path, extra_trends="")
    site_file.write_text(
        site_file.read_text() + '\n[[regimes]]\nname = "heat_lamps"\nstart = 2024-06-04\n'
    )
    site = load_site(site_file)
    f = write_wide(tmp_path, wide_frame(periods=96 * 3))
    with ingest.connect() as con:
        ingest.ingest_files(con, site, [f])
        df = ingest.build_clean(con, site)
        assert (
            df.loc[df["ts_utc"] < pd.Timestamp("2024-06-04 04:00", tz="UTC"), "regime"]
            .eq("initial")
            .all()
        )
        assert (
            df.loc[df["ts_utc"] >= pd.Timestamp("2024-06-04 04:00", tz="UTC"), "regime"]
            .eq("heat_lamps")
            .all()
        )
        regimes.record_regime(
            con, site, "drift_1", pd.Timestamp("2024-06-05 12:00"), source="residual_drift_sensor"
        )
        df = ingest.build_clean(con, site)
    assert df["regime"].unique().tolist() == ["initial", "heat_lamps", "drift_1"]
    assert (
        df.loc[df["ts_utc"] >= pd.Timestamp("2024-06-05 16:00", tz="UTC"), "regime"]
        .eq("drift_1")
        .all()
    )

"""Reprocessing by design: what a file means depends on the site file, so a corrected site file
re-derives everything from the archive, and says so; `--reprocess` does it on demand."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from pipeline.paths import warehouse_path
from pipeline.site.config import load_site
from pipeline.trends import ingest
from tests.dagster_sites import instance_with_sites
from tests.trend_files import WIDE_SITE, run_cli, wide_frame, with_points, write_site, write_wide

SITE_NAME = "test-wide"  # the CLI keeps each site in its own warehouse

BASE = WIDE_SITE.format(zone_unit="degF", extra_trends="")


def _ingest(tmp: Path, site_text: str, *files: Path, extra: tuple[str, ...] = ()) -> tuple:
    site = write_site(tmp, site_text)
    out = tmp / "summary.json"
    rc, stdout, stderr = run_cli(
        "ingest", "--site", str(site), *map(str, files), "--json", str(out), *extra
    )
    summary = json.loads(out.read_text()) if rc == 0 else None
    return rc, stdout, stderr, summary


def _clean(state: Path) -> pd.DataFrame:
    return pd.read_parquet(state / "clean" / "test-wide" / "clean_15min.parquet")


def test_a_plausible_wrong_unit_is_corrected_by_fixing_the_site_file(
    tmp_path: Path, isolated_state: Path
) -> None:
    # the load is logged in kW (-2.0 .. -2.3), the site file first says W: plausible, wrong
    f = write_wide(tmp_path, wide_frame())
    wrong = with_points(BASE, hvac_load='column = "LOAD", unit = "W"')
    rc, _, _, first = _ingest(tmp_path, wrong, f)
    assert rc == 0 and first["rows_kept"] == 96
    assert _clean(isolated_state)["hvac_load_w"].iloc[0] == pytest.approx(-2.0)

    rc, stdout, _, second = _ingest(tmp_path, BASE, f)  # the same file, the corrected site file
    assert rc == 0
    assert second["site_file_changed"] == "points.hvac_load.unit: 'W' -> 'kW'"
    assert (
        stdout[0]
        == "site file changed (points.hvac_load.unit: 'W' -> 'kW'): re-derived 1 archived file(s)"
    )
    assert [(x["rederived"], x["skipped"], x["rows_kept"]) for x in second["files"]] == [
        (True, False, 96)
    ]
    assert _clean(isolated_state)["hvac_load_w"].iloc[0] == pytest.approx(-2000.0)


def test_a_file_all_quarantined_by_a_wrong_unit_comes_back_when_the_unit_is_fixed(
    tmp_path: Path, isolated_state: Path
) -> None:
    # declared degC, logged in degF: every zone temperature is out of range
    f = write_wide(tmp_path, wide_frame())
    wrong = WIDE_SITE.format(zone_unit="degC", extra_trends="")
    rc, _, stderr, _ = _ingest(tmp_path, wrong, f)
    assert rc == 2 and len(stderr) == 1
    assert stderr[0] == (
        f"thermopilot ingest: error: {f}: site 'test-wide': no clean data (nothing was kept "
        "from trend.csv (96 of 96 rows quarantined): out_of_range 96)"
    )
    rc, _, _, summary = _ingest(tmp_path, BASE, f)  # no deletion of anything in between
    assert rc == 0 and summary["rows_kept"] == 96 and summary["quarantine_reasons"] == {}
    assert _clean(isolated_state)["zone_temp_c"].iloc[0] == pytest.approx((72 - 32) * 5 / 9)
    # the first derivation's quarantine is gone with it
    with ingest.connect(warehouse_path(SITE_NAME)) as con:
        assert con.execute("select count(*) from quarantine").fetchone()[0] == 0


def test_reprocess_derives_every_archived_file_again(tmp_path: Path) -> None:
    a = write_wide(tmp_path, wide_frame("2024-06-03"), name="a.csv")
    b = write_wide(tmp_path, wide_frame("2024-06-04"), name="b.csv")
    assert _ingest(tmp_path, BASE, a)[0] == 0
    rc, stdout, _, summary = _ingest(tmp_path, BASE, b, extra=("--reprocess",))
    assert rc == 0 and summary["site_file_changed"] == "reprocess requested"
    assert [(Path(x["path"]).name, x["rederived"], x["rows_kept"]) for x in summary["files"]] == [
        ("a.csv", True, 96),
        ("b.csv", False, 96),
    ]
    assert summary["clean_rows"] == 192
    rc, _, _, again = _ingest(tmp_path, BASE, a, b)  # nothing changed: a no-op
    assert rc == 0 and [x["skipped"] for x in again["files"]] == [True, True]


def test_a_missing_archive_copy_is_named_when_it_must_be_derived_again(
    tmp_path: Path, isolated_state: Path
) -> None:
    f = write_wide(tmp_path, wide_frame())
    assert _ingest(tmp_path, BASE, f)[0] == 0
    (archived,) = (isolated_state / "raw" / "test-wide").iterdir()
    archived.unlink()
    g = write_wide(tmp_path, wide_frame("2024-06-04"), name="b.csv")
    rc, _, stderr, _ = _ingest(tmp_path, BASE, g, extra=("--reprocess",))
    assert rc == 2 and len(stderr) == 1
    assert f"{archived}: the archived copy of {f.resolve()} is missing" in stderr[0]


def test_site_file_keys_that_do_not_change_the_reading_do_not_rederive(tmp_path: Path) -> None:
    """[cleaning], [model], [[regimes]] act after raw_trends: no need to read the files again."""
    f = write_wide(tmp_path, wide_frame())
    assert _ingest(tmp_path, BASE, f)[0] == 0
    other = BASE + "\n[cleaning]\nmax_fill_minutes = 30\n[model]\nmae_threshold_c = 0.7\n"
    rc, _, _, summary = _ingest(tmp_path, other, f)
    assert rc == 0 and summary["site_file_changed"] is None and summary["files"][0]["skipped"]


# raw_trends as a table of samples, as earlier versions stored it
EARLIER_LAYOUTS = {
    "sha256 and point per sample": "create table raw_trends (site varchar, sha256 varchar, "
    "ingest_seq bigint, line bigint, point varchar, role varchar, ts_utc timestamptz, "
    "value double)",
    "one row per sample, with next_ts": "create table raw_trends (site varchar, ingest_seq "
    "bigint, line bigint, role varchar, ts_utc timestamptz, value double, next_ts timestamptz)",
}


@pytest.mark.parametrize("layout", sorted(EARLIER_LAYOUTS))
def test_a_warehouse_of_an_earlier_layout_is_migrated_by_rederiving(
    tmp_path: Path, layout: str
) -> None:
    """Samples stored in an earlier layout are dropped and derived again from the archive on the
    next ingest: raw_files tells what was ingested, the archive has every byte."""
    site = load_site(write_site(tmp_path, BASE))
    f = write_wide(tmp_path, wide_frame())
    with ingest.connect() as con:
        ingest.ingest_files(con, site, [f])
        con.execute("drop view raw_trends; drop table raw_records; drop table raw_long")
        con.execute(EARLIER_LAYOUTS[layout])
        con.execute("insert into raw_trends (site, role) values ('test-wide', 'zone_temp')")
    with ingest.connect() as con:
        assert con.execute("select count(*) from raw_trends").fetchone()[0] == 0
        summary = ingest.ingest_files(con, site, [f])
        assert summary.site_file_changed == "derived by an earlier version of ThermoPilot"
        assert summary.rows_kept == 96
        assert con.execute("select count(*) from raw_trends").fetchone()[0] == 96 * 5


def test_the_dagster_asset_reprocesses_on_request(tmp_path: Path, isolated_state: Path) -> None:
    import dagster as dg

    from pipeline.defs import ingest as ingest_defs
    from pipeline.defs.resources import WarehouseResource
    from pipeline.defs.site_resource import SiteResource

    site_file = write_site(tmp_path, BASE)
    landing = isolated_state / "landing" / "test-wide"
    landing.mkdir(parents=True)
    write_wide(landing, wide_frame())
    resources = {
        "duckdb": WarehouseResource(database=str(isolated_state / "wh.duckdb")),
        "site": SiteResource(site_file=str(site_file)),
    }

    instance = instance_with_sites("test-wide")

    def materialize(reprocess: bool) -> dict:
        config = {"ops": {"raw_trends": {"config": {"reprocess": reprocess}}}}
        result = dg.materialize(
            [ingest_defs.raw_trends],
            resources=resources,
            run_config=config,
            instance=instance,
            partition_key="test-wide",
        )
        (mat,) = [
            m
            for m in result.get_asset_materialization_events()
            if m.asset_key.path == ["raw_trends"]
        ]
        return mat.materialization.metadata

    assert materialize(False)["site_file_changed"].value == ""
    again = materialize(True)
    assert again["site_file_changed"].value == "reprocess requested"
    assert (again["rows_in"].value, again["rows_kept"].value) == (96, 96)

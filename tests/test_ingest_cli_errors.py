"""No traceback reaches a user: every failure of input is exit 2 and one line naming the file
(and the line, where there is one); and no point vanishes at exit 0."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from pipeline.paths import PROJECT_ROOT
from tests.trend_files import WIDE_SITE, run_cli, wide_frame, wide_site, write_site, write_wide

LINK_SITE = str(PROJECT_ROOT / "sites" / "link_office.toml")
DAYS = ["--train-days", "2", "--val-days", "1", "--test-days", "1"]


def _site(tmp: Path, extra: str = "") -> str:
    return str(wide_site(tmp, extra_trends=extra))


def _clean_parquet_of_test_wide(tmp: Path) -> str:
    """A clean table written by `ingest` for site 'test-wide'."""
    out = tmp / "clean.parquet"
    rc, _, err = run_cli(
        "ingest", "--site", _site(tmp), str(write_wide(tmp, wide_frame())), "--out", str(out)
    )
    assert rc == 0, err
    return str(out)


CASES = [
    # (argv builder, the one line after "thermopilot COMMAND: error: ", as a format of tmp)
    (
        lambda t: ["ingest", "--site", _site(t), str(t)],
        "ingest",
        "{t}: is a directory (expected a CSV or parquet file)",
    ),
    (
        lambda t: [
            "ingest",
            "--site",
            _site(t, 'time_format = "%Y-%m-%d"'),
            str(write_wide(t, wide_frame(periods=3))),
        ],
        "ingest",
        "{t}/trend.csv, line 2: no value of time column 'Time' is a timestamp "
        "(first: '06/03/2024 00:00'; expected format '%Y-%m-%d')",
    ),
    (
        lambda t: [
            "ingest",
            "--site",
            str(
                write_site(
                    t,
                    WIDE_SITE.format(zone_unit="degF", extra_trends="").replace('"OCC"', '"ZN-T"'),
                )
            ),
            str(write_wide(t, wide_frame())),
        ],
        "ingest",
        "{t}/site.toml: (top level): points.zone_temp.column and points.occupancy.column are "
        "both 'ZN-T' (a column plays one role)",
    ),
    (
        lambda t: [
            "ingest",
            "--site",
            _site(t),
            str(write_wide(t, wide_frame())),
            "--wait",
            "soon",
        ],
        "ingest",
        "argument --wait: expected a number, got 'soon' (see --help)",
    ),
    (
        lambda t: ["fit", "--site", LINK_SITE, "--data", _clean_parquet_of_test_wide(t), *DAYS],
        "fit",
        "{t}/clean.parquet: a clean table of site 'test-wide', but the site "
        f"file {LINK_SITE} is for 'link-office': ingest this site's raw exports instead",
    ),
    (
        lambda t: [
            "fit",
            "--site",
            LINK_SITE,
            "--data",
            str(write_wide(t, pd.DataFrame({"Time": ["1717372800"], "temp_zone_0": ["70"]}))),
            *DAYS,
        ],
        "fit",
        "{t}/trend.csv, line 2: no value of time column 'Time' is a timestamp "
        "(first: '1717372800'; expected format '%m/%d/%Y %H:%M')",
    ),
]


@pytest.mark.parametrize(("argv", "command", "line"), CASES, ids=[c[2][:50] for c in CASES])
def test_bad_input_is_exit_2_and_one_line_naming_the_file(
    tmp_path: Path, argv, command: str, line: str
) -> None:
    rc, _, err = run_cli(*argv(tmp_path))
    assert rc == 2 and len(err) == 1, err
    assert err[0] == f"thermopilot {command}: error: " + line.format(t=tmp_path)


@pytest.mark.parametrize("shape", ["wide", "long"])
def test_a_point_missing_from_every_file_is_a_gap_never_measured(
    tmp_path: Path, shape: str
) -> None:
    """Ingested, not refused (another file may bring the point): every step is gap_flag 2 and
    the summary names the role."""
    if shape == "wide":
        site = _site(tmp_path)
        data = write_wide(tmp_path, wide_frame().drop(columns=["SOL"]))
        missing = ["SOL"]
    else:
        from tests.trend_files import LONG_SITE

        site = str(write_site(tmp_path, LONG_SITE))
        t = pd.date_range("2024-06-03", periods=8, freq="15min", tz="UTC")
        rows = [
            (ti.isoformat(), p, v)
            for ti in t
            for p, v in [
                ("RM1.ZN-T", 70),
                ("OAT", 50),
                ("RM1.OCC", 1),
                ("AHU1.SA-F", 300),
                ("AHU1.SA-T", 55),
            ]
        ]
        data = tmp_path / "long.csv"
        pd.DataFrame(rows, columns=["timestamp", "point", "value"]).to_csv(data, index=False)
        missing = ["SOLAR"]
    out = tmp_path / "summary.json"
    rc, stdout, _ = run_cli("ingest", "--site", site, str(data), "--json", str(out))
    summary = json.loads(out.read_text())
    assert rc == 0 and summary["roles_without_data"] == ["solar"]
    assert summary["files"][0]["missing_points"] == missing
    assert set(summary["gap_steps"]) == {"2"}
    assert "solar: no reading in any file: every step is a gap (gap_flag 2)" in stdout
    clean = pd.read_parquet(summary["clean_parquet"])
    assert clean["solar_w_m2"].isna().all() and clean["gap_flag"].eq(2).all()

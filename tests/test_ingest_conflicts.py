"""One conflict policy, within a file and across files: the same instant read with different
values is quarantined with both sources named, unless the site file declares a precedence."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest

from pipeline.paths import warehouse_path
from pipeline.trends import ingest
from tests.trend_files import WIDE_SITE, run_cli, wide_frame, with_trends, write_site, write_wide

BASE = WIDE_SITE.format(zone_unit="degF", extra_trends="")
SITE_NAME = "test-wide"  # the CLI keeps each site in its own warehouse
NEWEST = with_trends(BASE, 'on_conflict = "newest_file"')
STEP = 10  # the line of each file that the correction changes (a 15-minute step)


def _files(tmp: Path) -> tuple[Path, Path]:
    """A and A_corrected: the same export, one zone reading fixed (72.5 -> 99 degF)."""
    a = write_wide(tmp, wide_frame(), name="A.csv")
    fixed = wide_frame()
    fixed.loc[STEP, "ZN-T"] = "99"
    a_corrected = write_wide(tmp, fixed, name="A_corrected.csv")
    os.utime(a, (1_700_000_000, 1_700_000_000))
    os.utime(a_corrected, (1_700_086_400, 1_700_086_400))  # modified a day later
    return a, a_corrected


def _run(tmp: Path, site_text: str, *files: Path) -> dict:
    site = write_site(tmp, site_text)
    out = tmp / "summary.json"
    rc, _, err = run_cli("ingest", "--site", str(site), *map(str, files), "--json", str(out))
    assert rc == 0, err
    return json.loads(out.read_text())


def _zone_at_step(summary: dict) -> tuple[float, int]:
    clean = pd.read_parquet(summary["clean_parquet"])
    row = clean.iloc[STEP]
    return round(float(row["zone_temp_c"]), 4), int(row["gap_flag"])


CORRECTED_C = round((99 - 32) * 5 / 9, 4)
ORIGINAL_C = round((72 + (STEP % 8) * 0.25 - 32) * 5 / 9, 4)
PREVIOUS_C = round((72 + ((STEP - 1) % 8) * 0.25 - 32) * 5 / 9, 4)  # the line before the step

CASES = [
    # (policy, argument order, quarantine reasons per file, kept file, zone temp at the step)
    (
        "quarantine",
        ("A_corrected", "A"),
        {"A_corrected": {"duplicate_conflict": 1}, "A": {"duplicate_conflict": 1}},
        None,
    ),
    (
        "quarantine",
        ("A", "A_corrected"),
        {"A": {"duplicate_conflict": 1}, "A_corrected": {"duplicate_conflict": 1}},
        None,
    ),
    (
        "newest_file",
        ("A_corrected", "A"),
        {"A_corrected": {}, "A": {"superseded": 1}},
        "A_corrected",
    ),
    (
        "newest_file",
        ("A", "A_corrected"),
        {"A": {"superseded": 1}, "A_corrected": {}},
        "A_corrected",
    ),
]


@pytest.mark.parametrize(
    ("policy", "order", "reasons", "kept"), CASES, ids=[f"{c[0]}-{'-'.join(c[1])}" for c in CASES]
)
def test_two_files_that_disagree_in_one_command(
    tmp_path: Path, policy: str, order: tuple[str, str], reasons: dict, kept: str | None
) -> None:
    a, a_corrected = _files(tmp_path)
    paths = {"A": a, "A_corrected": a_corrected}
    summary = _run(
        tmp_path, NEWEST if policy == "newest_file" else BASE, *(paths[n] for n in order)
    )
    got = {Path(f["path"]).stem: f["quarantine_reasons"] for f in summary["files"]}
    assert got == reasons
    assert summary["rows_in"] == 192 == summary["rows_kept"] + summary["rows_quarantined"]
    (between,) = summary["conflicts"]["between"]
    assert sorted(Path(f).stem for f in between["files"]) == ["A", "A_corrected"]
    assert between["readings"] == 1 and summary["conflicts"]["readings"] == 1
    assert summary["conflicts"]["on_conflict"] == policy
    assert (Path(between["kept"]).stem if between["kept"] else None) == kept
    zone, flag = _zone_at_step(summary)
    if kept:  # the correction stands, whatever the order of the arguments
        assert (zone, flag) == (CORRECTED_C, 0)
    else:  # neither reading is trusted: the previous one holds (for up to max_hold_minutes)
        assert (zone, flag) == (PREVIOUS_C, 0) and zone not in (ORIGINAL_C, CORRECTED_C)


def test_a_correction_ingested_later_moves_the_earlier_reading_to_quarantine(
    tmp_path: Path,
) -> None:
    a, a_corrected = _files(tmp_path)
    _run(tmp_path, BASE, a)
    summary = _run(tmp_path, BASE, a_corrected)
    assert summary["files"][0]["quarantine_reasons"] == {"duplicate_conflict": 1}
    with ingest.connect(warehouse_path(SITE_NAME)) as con:
        rows = con.execute(
            "select source_path, line, reason, conflict_with, raw_value from quarantine order by source_path"
        ).fetchall()
        counts = con.execute(
            "select source_path, rows_in, rows_kept, rows_quarantined from raw_files order by ingest_seq"
        ).fetchall()
    line = STEP + 2  # header is line 1
    assert [(Path(p).name, ln, r) for p, ln, r, _, _ in rows] == [
        ("A.csv", line, "duplicate_conflict"),
        ("A_corrected.csv", line, "duplicate_conflict"),
    ]
    assert rows[0][3] == f"{a_corrected.resolve()} line {line}"  # each names the other
    assert rows[1][3] == f"{a.resolve()} line {line}"
    assert "ZN-T=72.5" in rows[0][4]  # the earlier reading, back in its logged unit
    assert [(n, k, q) for _, n, k, q in counts] == [(96, 95, 1), (96, 95, 1)]


def test_overlapping_exports_that_agree_are_no_conflict(tmp_path: Path) -> None:
    first = write_wide(tmp_path, wide_frame(periods=60), name="jan.csv")
    second = write_wide(tmp_path, wide_frame(periods=96), name="jan_and_more.csv")
    summary = _run(tmp_path, BASE, first, second)
    assert summary["conflicts"]["readings"] == 0 and summary["rows_quarantined"] == 0
    assert summary["clean_rows"] == 96 and summary["gap_steps"] == {"0": 96}


def test_conflicts_within_a_file_name_the_other_lines(tmp_path: Path) -> None:
    df = wide_frame(periods=8)
    dup = df.iloc[[3]].copy()
    dup["ZN-T"] = "99"
    summary = _run(tmp_path, BASE, write_wide(tmp_path, pd.concat([df, dup])))
    assert summary["quarantine_reasons"] == {"duplicate_conflict": 2}
    with ingest.connect(warehouse_path(SITE_NAME)) as con:
        rows = con.execute("select line, conflict_with from quarantine order by line").fetchall()
    assert rows == [(5, "lines 5, 10"), (10, "lines 5, 10")]

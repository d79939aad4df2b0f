"""Output paths are checked before the work starts, and arguments within stated ranges
(issue 22, family 7): a `--json` at a directory or an unwritable place, a `--save` at an
existing file, `--train-days 1e308` or `--seed 99999999999999999999` is one line at exit 2,
before anything is computed; JSON is written atomically."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.cli.outputs import write_json
from pipeline.paths import PROJECT_ROOT
from tests.trend_files import run_cli, wide_frame, wide_site, write_wide

LINK = str(PROJECT_ROOT / "sites" / "link_office.toml")


def _fit(*extra: str, data: str = "nope.csv") -> tuple[int, list[str]]:
    rc, _, err = run_cli(
        "fit", "--site", LINK, "--data", data,
        "--train-days", "2", "--val-days", "1", "--test-days", "1", *extra,
    )  # fmt: skip
    return rc, err


@pytest.mark.parametrize(
    ("flag", "value", "says"),
    [
        ("--train-days", "1e308", "argument --train-days: must be at most 36600 days, got '1e308'"),
        ("--train-days", "1e9", "argument --train-days: must be at most 36600 days, got '1e9'"),
        ("--seed", "99999999999999999999", "argument --seed: must be in [0, 4294967295]"),
        ("--seed", "-1", "argument --seed: must be in [0, 4294967295]"),
    ],
)
def test_arguments_out_of_range_are_one_line(flag, value, says) -> None:
    rc, _, err = run_cli("fit", "--site", LINK, "--data", "x.csv", "--train-days", "2",
                         "--val-days", "1", "--test-days", "1", flag, value)  # fmt: skip
    assert rc == 2 and len(err) == 1 and says in err[0], err


def test_outputs_are_checked_before_any_work(tmp_path: Path) -> None:
    site, csv = str(wide_site(tmp_path)), str(write_wide(tmp_path, wide_frame(periods=8)))
    (tmp_path / "afile").write_text("x")
    cases = [
        (["ingest", "--site", site, csv, "--json", str(tmp_path)], "--json", "is a directory"),
        (["ingest", "--site", site, csv, "--json", "/proc/summary.json"], "--json", "cannot write in /proc"),
        (["ingest", "--site", site, csv, "--out", str(tmp_path)], "--out", "is a directory"),
        (["site", "simulate", "--days", "1", "--out", str(tmp_path / "afile")], "--out", "is a file (expected a folder)"),
    ]  # fmt: skip
    for argv, flag, says in cases:
        rc, _, err = run_cli(*argv)
        assert rc == 2 and len(err) == 1 and f"{flag} " in err[0] and says in err[0], (argv, err)
    # nothing was ingested: the check came first
    assert not (Path(tmp_path) / "state").exists() or not any(
        (tmp_path / "state").rglob("*.duckdb")
    )


def test_a_fit_save_into_an_existing_file_is_refused_before_fitting(tmp_path: Path) -> None:
    (tmp_path / "model").write_text("not a folder")
    rc, err = _fit("--save", str(tmp_path / "model"))
    assert (
        rc == 2
        and len(err) == 1
        and "--save" in err[0]
        and "is a file (expected a folder)" in err[0]
    )


def test_json_is_written_atomically(tmp_path: Path) -> None:
    target = tmp_path / "deep" / "out.json"
    write_json(target, {"a": 1})
    assert json.loads(target.read_text()) == {"a": 1}

    class Boom:  # fails half-way through the dump
        def __str__(self) -> str:
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        write_json(target, {"a": list(range(10_000)), "b": Boom()})
    assert json.loads(target.read_text()) == {"a": 1}  # the old file, whole
    assert [p.name for p in target.parent.iterdir()] == ["out.json"]

"""The CLI speaks with one voice: bad input is exit 2 and one line naming the argument or file,
argparse's own errors included; a bug is not bad input (exit 1 with its traceback)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline import cli
from pipeline.paths import PROJECT_ROOT

SITE = str(PROJECT_ROOT / "sites" / "link_office.toml")
DAYS = ["--train-days", "1", "--val-days", "1", "--test-days", "1"]
REAL = str(PROJECT_ROOT.parent / "shared" / "data" / "link_office_2021" / "link_office_2021.csv")


def _data(tmp: Path) -> str:
    f = tmp / "x.csv"
    f.write_text("Time,temp_zone_0\n")
    return str(f)


CASES = [
    # (argv builder, command in the message, text the one line must contain)
    (
        lambda t: ["fit", "--site", SITE, "--data", _data(t), *DAYS[:3], "inf", *DAYS[4:]],
        "fit",
        "argument --val-days: must be a finite number > 0, got 'inf'",
    ),
    (
        lambda t: ["fit", "--site", SITE, "--data", _data(t), "--train-days", "nan", *DAYS[2:]],
        "fit",
        "argument --train-days: must be a finite number > 0, got 'nan'",
    ),
    (
        lambda t: ["fit", "--site", SITE, "--data", _data(t), "--train-days", "0", *DAYS[2:]],
        "fit",
        "argument --train-days: must be a finite number > 0, got '0'",
    ),
    (
        lambda t: ["fit", "--site", SITE, *DAYS],
        "fit",
        "the following arguments are required: --data",
    ),
    (
        lambda t: ["fit", "--site", SITE, "--data", str(t / "nope.csv"), *DAYS],
        "fit",
        "nope.csv: file not found",
    ),
    (
        lambda t: ["fit", "--site", str(t / "no.toml"), "--data", _data(t), *DAYS],
        "fit",
        "no.toml: file not found",
    ),
    (
        lambda t: ["ingest", "--site", str(t / "no.toml"), _data(t)],
        "ingest",
        "no.toml: site file not found",
    ),
    (
        lambda t: [
            "study",
            "--site",
            SITE,
            "--data",
            _data(t),
            "--train-days",
            "a,b",
            "--val-days",
            "1",
            "--test-days",
            "1",
            "--seeds",
            "1",
        ],
        "study",
        "expected comma-separated whole days, got 'a,b'",
    ),
    (lambda t: ["nonsense"], "thermopilot", "invalid choice: 'nonsense'"),
    (
        lambda t: [
            "fit",
            "--site",
            SITE,
            "--data",
            REAL,
            "--train-days",
            "1",
            "--val-days",
            "3",
            "--test-days",
            "3",
        ],
        "fit",
        "the train span (--train-days 1) holds no complete 192-step window",
    ),
]


@pytest.mark.parametrize(("argv", "command", "text"), CASES, ids=[c[2][:40] for c in CASES])
def test_bad_input_is_exit_2_and_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv, command: str, text: str
) -> None:
    args = argv(tmp_path)
    if REAL in args and not Path(REAL).is_file():
        pytest.skip(f"real data set not at {REAL}")
    rc = cli.main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1, err
    prefix = "thermopilot: error:" if command == "thermopilot" else f"thermopilot {command}: error:"
    assert err[0].startswith(prefix) and text in err[0]


def test_a_bug_is_not_bad_input(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """An unexpected exception escapes (exit 1 with a traceback), not a tidy exit 2."""
    from pipeline.cli import fit

    def broken(args: object) -> None:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(fit, "_load_inputs", broken)
    with pytest.raises(ZeroDivisionError):
        cli.main(["fit", "--site", SITE, "--data", _data(tmp_path), *DAYS])

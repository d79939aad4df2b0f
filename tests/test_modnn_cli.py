"""`thermopilot fit`: bad input gives exit code 2 and one line; a short real run writes the JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.cli.fit import main
from pipeline.datasets import link_office_csv
from pipeline.paths import PROJECT_ROOT

SITE = PROJECT_ROOT / "sites" / "link_office.toml"


def test_missing_data_file_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        ["fit", "--site", str(SITE), "--data", str(tmp_path / "nope.csv")]
        + ["--train-days", "1", "--val-days", "1", "--test-days", "1"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "nope.csv: file not found" in err[0]


@pytest.mark.realdata
@pytest.mark.skipif(not link_office_csv().is_file(), reason="real data set not in ../shared/data")
def test_short_real_fit_writes_json(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("THERMOPILOT_STATE", str(tmp_path / "state"))
    out = tmp_path / "fit.json"
    rc = main(
        ["fit", "--site", str(SITE), "--data", str(link_office_csv())]
        + ["--train-days", "4", "--val-days", "2", "--test-days", "2", "--epochs", "2"]
        + ["--seed", "0", "--json", str(out)]
    )
    assert rc == 0
    m = json.loads(out.read_text())
    for key in (
        "variant",
        "mae_c",
        "rmse_c",
        "trv_ch",
        "trv_plus_ch",
        "trv_minus_ch",
        "wrong_sign_fraction",
        "n_test_windows",
        "epochs",
        "train_seconds",
    ):
        assert key in m
    assert set(m["mae_by_lead_c"]) == {"1h", "6h", "24h"}
    assert m["n_test_windows"] == 2 * 96 - 96 + 1 and m["epochs"] == 2
    assert m["trv_ch"] == 0 and m["wrong_sign_fraction"] == 0
    err = capsys.readouterr().err
    assert "epoch   1/2" in err and "eta" in err

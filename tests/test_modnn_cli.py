"""`thermopilot fit`: bad input gives exit code 2 and one line; a short real run writes the JSON."""

from __future__ import annotations

import json
import re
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


def _site_with(tmp_path: Path, fit_table: str) -> Path:
    site = tmp_path / "site.toml"
    text = SITE.read_text().split("[model]")[0]
    site.write_text(text + "[model]\n[model.fit]\n" + fit_table)
    return site


def test_site_model_fit_settings_reach_the_config(tmp_path: Path) -> None:
    from pipeline.cli.fit import _site_model_changes
    from pipeline.site.config import load_site

    site = _site_with(tmp_path, "fb_slope_max = 10\nbatch_size = 128\nthermal_mass = true\n")
    changes = _site_model_changes(load_site(site), site)
    assert changes == {"fb_slope_max": 10.0, "batch_size": 128, "thermal_mass": True}
    assert isinstance(changes["fb_slope_max"], float)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("nope = 1\n", "model.fit.nope: not a model setting"),
        ("seed = 3\n", "model.fit.seed: not a model setting"),  # the --seed flag's
        ("batch_size = 1.5\n", "model.fit.batch_size: expected int"),
        ("thermal_mass = 1\n", "model.fit.thermal_mass: expected bool"),
        (
            "encoder_teacher_ratio = 2.0\n",
            "model.fit: encoder_teacher_ratio must be in [0.0, 1.0], got 2.0",
        ),
    ],
)
def test_bad_site_model_fit_settings_name_the_key(tmp_path: Path, table: str, message: str) -> None:
    """Refused when the site file is read, so every command says so, not only `fit`."""
    from pipeline.site.config import SiteFileError, load_site

    site = _site_with(tmp_path, table)
    with pytest.raises(SiteFileError, match=re.escape(message)) as e:
        load_site(site)
    assert str(e.value).startswith(str(site)) and "\n" not in str(e.value)


def test_the_model_asset_takes_the_same_site_settings_as_the_fit_command() -> None:
    import argparse

    from pipeline.cli.fit import _model_config as cli_config
    from pipeline.defs.model import ModelTrainingConfig
    from pipeline.defs.model import _model_config as asset_config
    from pipeline.site.config import load_site

    site_path = Path("sites/link_office.toml")
    site = load_site(site_path)
    assert site.model.fit  # the real office's file sets some
    args = argparse.Namespace(
        site=site_path, variant="pimodnn", seed=0, threads=1, epochs=None, patience=None
    )
    via_cli = cli_config(args, site)
    via_asset = asset_config(ModelTrainingConfig(), site.model.fit)
    assert via_asset == via_cli
    assert via_asset.fb_slope_max == site.model.fit["fb_slope_max"]
    # the run's own settings win over the site file's
    assert asset_config(ModelTrainingConfig(epochs=3), {"epochs": 50}).epochs == 3
    assert asset_config(ModelTrainingConfig(), {"epochs": 50}).epochs == 50


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("fit_table", "cause"),
    [
        ("alpha = inf", "model.fit: alpha must be a finite number, got inf"),
        ("lr = 1e30", "model.fit: lr must be in [0.0, 10.0], got 1e+30"),
        ("max_train_windows = 0", "max_train_windows = 0: no window to train on"),
    ],
)
def test_a_fit_that_learned_nothing_is_exit_2_and_saves_nothing(
    tmp_path: Path, link_csv: Path, capsys: pytest.CaptureFixture[str], fit_table: str, cause: str
) -> None:
    """It once reported the MAE and TRV of an untrained model at exit 0."""
    text = re.sub(r"(?ms)^\[model\.fit\].*?(?=^\[|\Z)", "", SITE.read_text())
    site = tmp_path / "site.toml"
    site.write_text(text + f"\n[model.fit]\n{fit_table}\n")
    out = tmp_path / "fit.json"
    rc = main(
        ["fit", "--site", str(site), "--data", str(link_csv)]
        + ["--train-days", "4", "--val-days", "2", "--test-days", "2", "--epochs", "2"]
        + ["--save", str(tmp_path / "model"), "--json", str(out)]
    )
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "error" in ln]
    assert rc == 2 and len(err) == 1 and cause in err[0], err
    assert not out.exists() and not (tmp_path / "model").exists()


def test_fit_workers_die_with_their_parent(tmp_path: Path) -> None:
    """kill -9 of the parent: its spawned worker goes too (PR_SET_PDEATHSIG), not an orphan."""
    import os
    import signal
    import subprocess
    import sys
    import time

    code = (
        "import os, time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from multiprocessing import get_context\n"
        "from pipeline.study.workers import die_with_parent\n"
        "if __name__ == '__main__':\n"
        "    pool = ProcessPoolExecutor(1, mp_context=get_context('spawn'), initializer=die_with_parent)\n"
        "    print(pool.submit(os.getpid).result(), flush=True)\n"
        "    pool.submit(time.sleep, 60)\n"
        "    time.sleep(60)\n"
    )
    script = tmp_path / "parent.py"
    script.write_text(code)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    worker = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(worker, signal.SIGKILL)
        raise AssertionError(f"worker {worker} outlived its parent")

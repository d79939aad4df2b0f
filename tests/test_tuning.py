"""Zone-model tuning (pipeline/study/tuning.py, `thermopilot tune`, `fit --tuned`): the study
never reads the test span, repeats itself, keeps the constraint in every trial, re-uses what it
has, prunes through the fit's own epochs, and the site file's [model.fit] wins key by key.

Real parts on small data: Optuna's TPE sampler and RDB storage on SQLite, the real fit."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.modnn.config import BOUNDS, SEARCH_SPACE, ModelConfig
from pipeline.modnn.windows import split_spans
from pipeline.paths import PROJECT_ROOT
from pipeline.study import tuning
from tests.control_fixtures import clean_table

LEVELS = (-4.0, -2.0, 0.0, 2.0, 4.0)
SMALL = ModelConfig(epochs=3, patience=2)  # three epochs a trial: the study, not the fit, is tested


def _problem(clean: pd.DataFrame) -> tuple[pd.DataFrame, object]:
    return clean, split_spans(clean, 6, 2, 3)


def _tune(
    clean: pd.DataFrame, folder: Path, trials: int = 3, seed: int = 0, finalists: int = 4
) -> dict:
    clean, spans = _problem(clean)
    budget = tuning.Budget(trials, finalists=finalists)
    return tuning.tune("t", clean, spans, SMALL, [], LEVELS, budget, folder=folder, seed=seed)


def _trials(out: dict) -> list[tuple]:
    return [(t["state"], t["value_c"], t["params"]) for t in out["trials"]]


def test_the_search_space_is_model_settings_within_their_stated_bounds() -> None:
    fields = {f.name: f for f in dataclasses.fields(ModelConfig)}
    for p in SEARCH_SPACE:
        assert p.name in fields, p.name
        default = getattr(ModelConfig(), p.name)
        if p.kind == "bool":
            assert isinstance(default, bool), p.name
            continue
        lo, hi = BOUNDS[p.name]
        assert lo <= p.low < p.high <= hi, p.name
        assert isinstance(default, int if p.kind == "int" else float), p.name
    # what a variant searches follows its priors; [model.fit] keys are not searched
    names = {p.name for p in tuning.search_space(ModelConfig(variant="lstm"))}
    assert "lstm_hidden" in names and not names & {"fb_slope_max", "alpha", "thermal_mass"}
    names = {p.name for p in tuning.search_space(ModelConfig(variant="modnn_l"))}
    assert "alpha" not in names and "fb_slope_max" in names  # modnn_l has no physics loss
    names = {p.name for p in tuning.search_space(ModelConfig(), ["thermal_mass", "lr"])}
    assert not names & {"thermal_mass", "lr", "lstm_hidden"} and "fb_slope_max" in names


def test_the_objective_never_reads_the_test_span(tmp_path: Path) -> None:
    clean = clean_table(11)
    _, spans = _problem(clean)
    first = _tune(clean, tmp_path / "a")
    garbage = clean.copy()
    test_rows = garbage.index[spans.test.start : spans.test.stop]
    rng = np.random.default_rng(1)
    for col in ("zone_temp_c", "outdoor_temp_c", "hvac_load_w", "solar_w_m2"):
        garbage.loc[test_rows, col] = rng.uniform(-1e4, 1e4, len(test_rows))
    garbage.loc[test_rows[::7], "zone_temp_c"] = np.nan
    second = _tune(garbage, tmp_path / "b")
    assert second["key"] == first["key"]  # the problem is the same problem
    assert second["best_params"] == first["best_params"]
    assert second["best_value_c"] == first["best_value_c"]
    assert _trials(second) == _trials(first)
    # the other way round: a change inside the validation span is a different study
    changed = clean.copy()
    changed.loc[changed.index[spans.val.start + 10], "zone_temp_c"] += 1.0
    k = tuning.problem_key(changed, spans, SMALL, tuning.search_space(SMALL), LEVELS)
    assert k != first["key"]


def test_the_same_data_seed_and_trials_give_the_same_study(tmp_path: Path) -> None:
    clean = clean_table(11)
    a = _tune(clean, tmp_path / "a", trials=4)
    b = _tune(clean, tmp_path / "b", trials=4)
    assert _trials(a) == _trials(b) and a["best_params"] == b["best_params"]
    assert len({json.dumps(t["params"], sort_keys=True) for t in a["trials"]}) == 4  # it searched
    base = {p.name: getattr(SMALL, p.name) for p in tuning.search_space(SMALL)}
    assert a["trials"][0]["params"] == base  # the defaults are the first trial
    other = _tune(clean, tmp_path / "c", trials=4, seed=1)
    assert other["study"] != a["study"] and _trials(other) != _trials(a)


def test_every_trial_of_the_constrained_model_keeps_trv_zero_and_the_sign(tmp_path: Path) -> None:
    out = _tune(clean_table(11), tmp_path, trials=5)
    complete = [t for t in out["trials"] if t["state"] == "complete"]
    assert len(complete) == 5
    assert all(t["trv_ch"] == 0 and t["wrong_sign_fraction"] == 0 for t in complete)
    assert out["max_trv_ch"] == 0 and out["max_wrong_sign_fraction"] == 0
    # the study's settings really varied the structure the proof has to cover
    assert {t["params"]["thermal_mass"] for t in complete} == {False, True}


def test_a_stored_study_is_reused_and_a_larger_budget_runs_only_the_rest(tmp_path: Path) -> None:
    clean = clean_table(11)
    first = _tune(clean, tmp_path, trials=2)
    assert first["reused_trials"] == 0 and first["n_trials"] == 2
    again = _tune(clean, tmp_path, trials=2)
    assert again["reused_trials"] == 2 and _trials(again) == _trials(first)
    assert again["finalists"] == first["finalists"]  # kept in the study: not fitted again
    more = _tune(clean, tmp_path, trials=3)
    assert more["reused_trials"] == 2 and more["n_trials"] == 3
    assert _trials(more)[:2] == _trials(first)
    # days after the test span (a weekly retrain's new data) leave the rows it reads alone
    longer = clean_table(14)
    a = _tune(longer.iloc[: 11 * 96], tmp_path / "short", trials=2)
    b = _tune(longer, tmp_path / "short", trials=2)
    assert b["key"] == a["key"] and b["reused_trials"] == 2
    stored = tuning.stored(tmp_path, first["key"])
    assert stored is not None and stored["n_trials"] == 3
    assert set(more["plots"]) >= {"optimization_history"}
    assert all(Path(p).is_file() for p in more["plots"].values())


def test_the_finalists_mean_over_three_seeds_chooses(tmp_path: Path) -> None:
    out = _tune(clean_table(11), tmp_path, trials=4)
    final = out["finalists"]
    complete = sorted(
        (t for t in out["trials"] if t["state"] == "complete"), key=lambda t: t["value_c"]
    )
    top = [t["number"] for t in complete[:4]]
    assert [r["trial"] for r in final][:4] == top
    # the base settings (trial 0) are a finalist whatever their seed-0 value
    assert [r["trial"] for r in final] == top + ([] if 0 in top else [0])
    assert [r["trial"] for r in final if r["base_settings"]] == [0]
    value = {t["number"]: t["value_c"] for t in complete}
    for r in final:
        by_seed = r["value_by_seed_c"]
        assert set(by_seed) == {"0", "1", "2"} and by_seed["0"] == value[r["trial"]]
        assert r["mean_c"] == pytest.approx(sum(by_seed.values()) / 3, abs=1e-6)
        assert r["max_trv_ch"] == 0 and r["max_wrong_sign_fraction"] == 0
    chosen = min(final, key=lambda r: r["mean_c"])
    assert out["best_trial"] == chosen["trial"] and out["best_params"] == chosen["params"]
    assert out["best_value_c"] == chosen["mean_c"] and out["study_best_trial"] == final[0]["trial"]
    alone = _tune(clean_table(11), tmp_path / "alone", trials=4, finalists=0)
    assert alone["finalists"] == [] and alone["best_trial"] == alone["study_best_trial"]


def test_the_fit_reports_each_epoch_to_the_pruner(tmp_path: Path) -> None:
    clean, spans = _problem(clean_table(11))
    problem = tuning.Problem.make(clean, spans, SMALL, tuning.search_space(SMALL), LEVELS)
    study = optuna.create_study(pruner=optuna.pruners.ThresholdPruner(upper=0.0))
    study.optimize(problem.objective, n_trials=1)
    (t,) = study.trials
    assert t.state == optuna.trial.TrialState.PRUNED
    assert t.user_attrs["pruned_at_epoch"] == 1 and list(t.intermediate_values) == [1]


def test_budget_and_site_file_tuning_settings_are_checked(tmp_path: Path) -> None:
    from pipeline.site.config import SiteFileError, load_site

    for bad in (
        dict(trials=0),
        dict(trials=1, timeout_s=0.0),
        dict(trials=1, workers=0),
        dict(trials=1, finalists=-1),
    ):
        with pytest.raises(ValueError):
            tuning.Budget(**bad)
    site = tmp_path / "s.toml"
    text = (PROJECT_ROOT / "sites" / "link_office.toml").read_text()
    site.write_text(text + "\n[model.tune]\ntrials = -1\n")
    with pytest.raises(SiteFileError, match="model.tune.trials"):
        load_site(site)


def _wide_csv(clean: pd.DataFrame, path: Path) -> Path:
    """The synthetic zone as a wide trend export in the real office's format."""
    local = clean["ts_utc"].dt.tz_convert("America/New_York").dt.tz_localize(None)
    f = clean["zone_temp_c"] * 9 / 5 + 32
    pd.DataFrame(
        {
            "Time": local.dt.strftime("%m/%d/%Y %H:%M"),
            "temp_zone_0": f.round(3),
            "temp_outdoor": (clean["outdoor_temp_c"] * 9 / 5 + 32).round(3),
            "solar": clean["solar_w_m2"].round(2),
            "occ_0": clean["occupancy"],
            "phvac_0": clean["hvac_load_w"].round(2),
        }
    ).to_csv(path, index=False)
    return path


def test_tune_then_fit_tuned_from_the_command_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("THERMOPILOT_STATE", str(tmp_path / "state"))
    data = _wide_csv(clean_table(12), tmp_path / "trends.csv")
    text = (PROJECT_ROOT / "sites" / "link_office.toml").read_text()
    site = tmp_path / "site.toml"  # the real office's site file with one hand setting left
    site.write_text(text.split("[model.fit]")[0] + "[model.fit]\nthermal_mass = false\n")
    split = ["--train-days", "6", "--val-days", "2", "--test-days", "3", "--epochs", "3"]
    common = ["--site", str(site), "--data", str(data), *split]
    fit_tuned = ["fit", *common, "--tuned", "--quiet", "--json", str(tmp_path / "fit.json")]
    assert main(fit_tuned) == 2  # nothing tuned yet: one line saying what to run
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "run `thermopilot tune`" in err[0]

    assert main(["tune", *common, "--trials", "2", "--json", str(tmp_path / "tune.json")]) == 0
    cap = capsys.readouterr()
    assert "trial 1/2:" in cap.err and "trial 2/2:" in cap.err and "best" in cap.out
    tuned = json.loads((tmp_path / "tune.json").read_text())
    assert "thermal_mass" not in tuned["best_params"]  # [model.fit] fixes it, not searched
    assert tuned["fixed_by_site_file"] == ["thermal_mass"]

    assert main(fit_tuned) == 0
    fit = json.loads((tmp_path / "fit.json").read_text())
    cfg = fit["provenance"]["config"]
    assert cfg["thermal_mass"] is False  # the site file wins
    for k, v in tuned["best_params"].items():
        assert cfg[k] == pytest.approx(v), k
    assert fit["tuning"]["study"] == tuned["study"] == fit["provenance"]["tuning"]["study"]
    assert fit["trv_ch"] == 0 and fit["wrong_sign_fraction"] == 0

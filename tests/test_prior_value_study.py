"""The prior-value study end to end on a tiny grid: fixed spans, cache, RI, report."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.datasets import link_office_csv, load_link_office
from pipeline.study.report import write_report
from pipeline.study.runner import StudyGrid, run_study, study_spans

pytestmark = pytest.mark.skipif(
    not link_office_csv().is_file(), reason="real data not in ../shared/data"
)


@pytest.fixture(scope="module")
def clean() -> pd.DataFrame:
    return load_link_office()


def test_every_size_shares_the_validation_and_test_spans(clean: pd.DataFrame) -> None:
    grid = StudyGrid(train_days=(7, 14, 30), val_days=7, test_days=15, seeds=1)
    spans = {c.train_days: study_spans(clean, c) for c in grid.cells()}
    assert {(s.val.start, s.test.start, s.test.stop) for s in spans.values()} == {
        (2880, 3552, 4992)
    }
    for days, s in spans.items():
        assert s.train.stop == s.val.start and s.train.n_rows == days * 96
    with pytest.raises(ValueError, match="needs 60 days"):
        study_spans(clean, StudyGrid(train_days=(38,), val_days=7, test_days=15).cells()[0])


def test_tiny_study_runs_caches_and_reports(clean: pd.DataFrame, tmp_path: Path) -> None:
    grid = StudyGrid(
        train_days=(2, 3),
        val_days=1,
        test_days=1,
        seeds=1,
        variants=("lstm", "modnn_lc", "pimodnn"),
        epochs=1,
        workers=2,
    )
    messages: list[str] = []
    first = run_study(clean, grid, tmp_path / "cells", progress=messages.append)
    assert len(first.runs) == 6 and first.cached == 0
    assert {(r["variant"], r["train_days"]) for r in first.runs} == {
        (v, d) for v in grid.variants for d in (2, 3)
    }
    for r in first.runs:
        if r["variant"] == "pimodnn":
            assert r["trv_ch"] == 0 and r["wrong_sign_fraction"] == 0
        assert r["epochs"] == 1 and r["n_test_windows"] > 0
    assert [r for r in first.runs if r["variant"] in ("pimodnn", "lstm")][0]["trv_curve"]
    # rule importance: structure (lstm -> modnn_lc) and constraint (modnn_lc -> ...) only where
    # both variants ran; pimodnn differs from modnn_lc by two rules, so no pair
    rules = {(r["rule"], r["base"]) for r in first.ri}
    assert rules == {("structure", "lstm")}
    again = run_study(clean, grid, tmp_path / "cells", progress=messages.append)
    assert again.cached == 6 and again.runs == first.runs
    assert any("6 cached, 0 to train" in m for m in messages)
    rep = write_report(again.as_dict(), tmp_path / "report", "tiny")
    md = Path(rep["markdown_path"]).read_text()
    assert "Hard constraints fix consistency." in md and "![Accuracy vs training days" in md
    assert all(Path(f).stat().st_size > 1000 for f in rep["figures"])

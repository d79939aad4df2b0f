"""Shared fixtures: every test gets its own state folder (warehouse, parquet, MLflow)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline import paths

LINK_CSV = paths.shared_data_dir() / "link_office_2021" / "link_office_2021.csv"
SITES = paths.PROJECT_ROOT / "sites"


@pytest.fixture(autouse=True)
def isolated_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    state = tmp_path / "state"
    monkeypatch.setenv("THERMOPILOT_STATE", str(state))
    monkeypatch.delenv("THERMOPILOT_DUCKDB", raising=False)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    return state


@pytest.fixture
def link_csv() -> Path:
    if not LINK_CSV.exists():
        pytest.skip(
            f"real data not present at {LINK_CSV} (it lives in ../shared/data beside the project)"
        )
    return LINK_CSV

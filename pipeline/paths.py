"""Where ThermoPilot keeps its state: one git-ignored folder, overridable for tests and CI."""

from __future__ import annotations

import os
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def state_dir() -> Path:
    """Root of everything ThermoPilot writes (warehouse, parquet, MLflow, Dagster home)."""
    root = Path(os.environ.get("THERMOPILOT_STATE", PROJECT_ROOT / "state"))
    root.mkdir(parents=True, exist_ok=True)
    return root


def warehouse_path(site_name: str | None = None) -> Path:
    """The site's own DuckDB file (state/warehouse/<site>.duckdb), so sites run side by side:
    DuckDB allows one writer per file. THERMOPILOT_DUCKDB pins one file for every site."""
    if "THERMOPILOT_DUCKDB" in os.environ:
        return Path(os.environ["THERMOPILOT_DUCKDB"])
    if site_name is None:
        return state_dir() / "warehouse.duckdb"
    p = state_dir() / "warehouse"
    p.mkdir(parents=True, exist_ok=True)
    return p / f"{site_name}.duckdb"


def landing_dir() -> Path:
    """Where raw trend exports arrive, one folder per site (users drop files there)."""
    p = state_dir() / "landing"
    p.mkdir(parents=True, exist_ok=True)
    return p


def site_landing_dir(site_name: str) -> Path:
    p = landing_dir() / site_name
    p.mkdir(parents=True, exist_ok=True)
    return p


def raw_archive_dir(site_name: str) -> Path:
    """Every ingested file, kept byte for byte under its content hash."""
    p = state_dir() / "raw" / site_name
    p.mkdir(parents=True, exist_ok=True)
    return p


def clean_parquet_path(site_name: str) -> Path:
    p = state_dir() / "clean" / site_name
    p.mkdir(parents=True, exist_ok=True)
    return p / "clean_15min.parquet"


def mlflow_dir() -> Path:
    p = state_dir() / "mlflow"
    (p / "artifacts").mkdir(parents=True, exist_ok=True)
    return p


def mlflow_tracking_uri() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI", f"sqlite:///{mlflow_dir() / 'mlflow.db'}")


def mlflow_artifact_root() -> str:
    return (mlflow_dir() / "artifacts").as_uri()


def shared_data_dir() -> Path:
    """The team's shared folder beside the project (absent on a user's fresh machine)."""
    return Path(os.environ.get("THERMOPILOT_SHARED", PROJECT_ROOT.parent / "shared")) / "data"

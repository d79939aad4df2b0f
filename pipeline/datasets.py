"""The shared real data set (../shared/data/link_office_2021), read through the normal
ingestion, for tests and benchmarks. It is read at run time and never copied into the repo."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pandas as pd

from pipeline.paths import PROJECT_ROOT, shared_data_dir

LINK_OFFICE_SITE = PROJECT_ROOT / "sites" / "link_office.toml"


def link_office_csv() -> Path:
    return shared_data_dir() / "link_office_2021" / "link_office_2021.csv"


def load_link_office() -> pd.DataFrame:
    """clean_15min of the real office zone, built by ingestion into a throwaway warehouse."""
    from pipeline.site.config import load_site
    from pipeline.trends.ingest import build_clean, connect, ingest_files

    site = load_site(LINK_OFFICE_SITE)
    with tempfile.TemporaryDirectory() as tmp, connect(Path(tmp) / "warehouse.duckdb") as con:
        ingest_files(con, site, [link_office_csv()])
        return build_clean(con, site)

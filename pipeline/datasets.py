"""Clean tables of exactly the files given (a throwaway warehouse, so fits are functions of their
inputs), and the shared real data set (../shared/data/link_office_2021) read that way for tests
and benchmarks. The data is read at run time and never copied into the repo."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from pipeline.paths import PROJECT_ROOT, shared_data_dir

if TYPE_CHECKING:
    from pipeline.site.config import SiteConfig

LINK_OFFICE_SITE = PROJECT_ROOT / "sites" / "link_office.toml"


def link_office_csv() -> Path:
    return shared_data_dir() / "link_office_2021" / "link_office_2021.csv"


def load_link_office() -> pd.DataFrame:
    """clean_15min of the real office zone, built by ingestion into a throwaway warehouse."""
    from pipeline.site.config import load_site

    return clean_from_files(load_site(LINK_OFFICE_SITE), [link_office_csv()])


@contextmanager
def _throwaway_state() -> Iterator[Path]:
    """A temporary THERMOPILOT_STATE (warehouse, raw archive), restored afterwards."""
    before = os.environ.get("THERMOPILOT_STATE")
    with tempfile.TemporaryDirectory(prefix="thermopilot-fit-") as tmp:
        os.environ["THERMOPILOT_STATE"] = tmp
        try:
            yield Path(tmp)
        finally:
            if before is None:
                os.environ.pop("THERMOPILOT_STATE", None)
            else:
                os.environ["THERMOPILOT_STATE"] = before


def clean_from_files(site: SiteConfig, files: Iterable[str | Path]) -> pd.DataFrame:
    """clean_15min of exactly `files`: ingested into a throwaway warehouse, so whatever else the
    site's own warehouse holds cannot leak in. Clean parquet files are read as they are."""
    from pipeline.trends.ingest import build_clean, connect, ingest_files, load_clean

    paths_ = [Path(f) for f in files]
    with _throwaway_state() as tmp:
        if paths_ and all(f.suffix == ".parquet" for f in paths_):
            return load_clean(site, paths_, database=tmp / "warehouse.duckdb")
        with connect(tmp / "warehouse.duckdb") as con:
            ingest_files(con, site, paths_)
            return build_clean(con, site)

"""The clean table is a function of its inputs, bit for bit: the fits and the study cache on its
content hash. DuckDB's parallel aggregates add floats in a varying order, so the models' only
order-dependent sums (trends_resampled's time-weighted means) add DECIMALs: exact, so the table
is the same on any number of threads; this builds the virtual site's table repeatedly, on two
threads and on one."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pandas as pd
import pytest

from pipeline.paths import PROJECT_ROOT
from pipeline.site.config import load_site
from pipeline.trends import ingest


@pytest.mark.slow
def test_identical_builds_give_identical_clean_tables(tmp_path: Path) -> None:
    from pipeline.virtual_site.simulate import simulate_site

    result = simulate_site(days=120, start=dt.date(2025, 5, 1), out_dir=tmp_path / "trends", seed=3)
    site = load_site(PROJECT_ROOT / "sites" / "virtual_office.toml")
    hashes = set()
    with ingest.connect(tmp_path / "wh.duckdb") as con:
        ingest.ingest_files(con, site, result.files)
        for n in (2, 2, 2, 2, 1):
            con.execute(f"SET threads TO {n}")
            df = ingest.build_clean(con, site)
            hashes.add(int(pd.util.hash_pandas_object(df, index=False).sum()))
            # building leaves the connection's own setting as it found it
            assert con.execute("select current_setting('threads')").fetchone()[0] == n
    assert len(hashes) == 1

"""Read one raw trend export (wide or long CSV, or parquet) into validated samples.

Accounting is by record (a line of the file): every record is either kept or quarantined
with one reason, so `rows_in == rows_kept + rows_quarantined` always holds. In a wide file
an empty cell means "no reading" (multi-rate exports leave blanks); garbage in any mapped
cell quarantines the whole line, since a half-trusted line is not worth the bookkeeping.
A file that cannot be read at all raises TrendFileError naming file, line and expectation.

The work happens in DuckDB (pipeline/trends/stage.py); this module reads a file on its own,
in a throwaway in-memory database, for callers that want the result as data frames.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from pipeline.site.config import SiteConfig
from pipeline.trends import source, stage
from pipeline.trends.errors import TrendFileError
from pipeline.trends.warehouse import memory_connection

__all__ = ["ParsedFile", "TrendFileError", "read_trend_file"]


@dataclass
class ParsedFile:
    """Samples that passed validation and the records that did not."""

    samples: pd.DataFrame  # line, point, role, ts_utc, value (SI)
    quarantine: pd.DataFrame  # line, point, raw_timestamp, raw_value, reason, conflict_with
    rows_in: int
    rows_kept: int
    points_found: list[str]

    @property
    def rows_quarantined(self) -> int:
        return self.rows_in - self.rows_kept


def read_trend_file(
    path: str | Path, site: SiteConfig, now: pd.Timestamp | None = None
) -> ParsedFile:
    """Parse and validate one export against the site file (read once, into a snapshot: a
    pipe or a process substitution works as a file does)."""
    with tempfile.TemporaryDirectory(prefix="thermopilot-read-") as tmp:
        return _read(Path(path), site, now, Path(tmp))


def _read(path: Path, site: SiteConfig, now: pd.Timestamp | None, tmp: Path) -> ParsedFile:
    data, sha, mtime = source.snapshot(path, tmp, site.trends.max_file_mb)
    src = source.inspect(path, site.trends.delimiter, data, sha, mtime)
    with memory_connection() as con:
        staged = stage.stage(con, src, site, now)
        samples = con.execute(
            f"select * from ({stage.samples_with_points_sql(staged)}) order by role, line"
        ).df()
        quarantine = con.execute(
            "select line, point, raw_timestamp, raw_value, reason, conflict_with from "
            f"({stage.quarantine_sql(staged, site.site.name, str(path))}) as q(site, sha256, "
            "source_path, line, point, raw_timestamp, raw_value, reason, conflict_with) order by line"
        ).df()
    samples["ts_utc"] = pd.to_datetime(samples["ts_utc"], utc=True)
    return ParsedFile(samples, quarantine, staged.rows_in, staged.rows_kept, staged.points_found)

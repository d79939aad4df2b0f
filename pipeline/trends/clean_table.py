"""A reference to one materialised clean_15min: where its parquet lies and what it held.

The Dagster assets hand this over instead of re-reading "the site's current parquet": the
hash pins the exact rows, so a model or report re-run later either sees the data its upstream
materialised or says plainly that the file changed since.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # imported where used: `thermopilot ingest` hashes files without pandas
    import pandas as pd


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class CleanTableChanged(RuntimeError):
    """The parquet behind a reference is not the one that was materialised."""


@dataclass(frozen=True)
class CleanTable:
    site: str
    parquet: str
    sha256: str
    rows: int
    start_utc: str
    stop_utc: str

    @classmethod
    def of(cls, site: str, parquet: Path, df: pd.DataFrame) -> CleanTable:
        return cls(
            site=site,
            parquet=str(parquet),
            sha256=file_sha256(parquet),
            rows=len(df),
            start_utc=str(df["ts_utc"].iloc[0]),
            stop_utc=str(df["ts_utc"].iloc[-1]),
        )

    def load(self) -> pd.DataFrame:
        path = Path(self.parquet)
        if not path.exists():
            raise CleanTableChanged(f"{path}: the clean table of site {self.site!r} is gone")
        now = file_sha256(path)
        if now != self.sha256:
            raise CleanTableChanged(
                f"{path}: changed since clean_15min was materialised (sha256 {now[:12]}, "
                f"expected {self.sha256[:12]}): materialise clean_15min again"
            )
        import pandas as pd

        return pd.read_parquet(path)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CleanTable:
        return cls(**d)

"""Regime boundaries: declared in the site file, or recorded later (by the drift sensor).

Recorded boundaries live in the warehouse table `regime_boundaries`, so clean_15min and the
training windows see them without anyone editing the site file.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pipeline.site.config import SiteConfig

if TYPE_CHECKING:  # imported where used: the CLI's ingest reads SCHEMA without pandas
    import pandas as pd

SCHEMA = """
create table if not exists regime_boundaries (
    site varchar, name varchar, start_utc timestamptz, source varchar, recorded_at timestamptz)
"""


def record_regime(con: Any, site: SiteConfig, name: str, start: pd.Timestamp, source: str) -> None:
    import pandas as pd

    con.execute(SCHEMA)
    start = pd.Timestamp(start)
    start = start.tz_localize(site.tz) if start.tzinfo is None else start
    con.execute(
        "insert into regime_boundaries values (?, ?, ?, ?, now())",
        [site.site.name, name, start.tz_convert("UTC").to_pydatetime(), source],
    )


def recorded_regimes(con: Any, site: SiteConfig) -> list[tuple[str, pd.Timestamp]]:
    import pandas as pd

    con.execute(SCHEMA)
    rows = con.execute(
        "select name, start_utc from regime_boundaries where site = ? order by start_utc",
        [site.site.name],
    ).fetchall()
    return [(str(n), pd.Timestamp(t).tz_convert("UTC")) for n, t in rows]


def all_boundaries(
    site: SiteConfig, recorded: list[tuple[str, pd.Timestamp]]
) -> list[tuple[str, pd.Timestamp]]:
    """Declared and recorded regime starts, in time order, as UTC timestamps."""
    import pandas as pd

    declared = [
        (r.name, pd.Timestamp(r.start_date).tz_localize(site.tz).tz_convert("UTC"))
        for r in site.regimes
    ]
    return sorted(declared + list(recorded), key=lambda x: x[1])


def regime_labels(ts_utc: pd.Series, boundaries: list[tuple[str, pd.Timestamp]]) -> pd.Series:
    """Regime in force at each step: 'initial' before the first boundary."""
    import pandas as pd

    labels = pd.Series("initial", index=ts_utc.index, dtype="object")
    for name, start in boundaries:
        labels[ts_utc >= start] = name
    return labels

"""Timestamps of BMS exports to UTC: offsets, or naive local time across daylight-saving jumps."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

_OFFSET = re.compile(r"(Z|[+-]\d{2}:?\d{2})$")


def has_offset(sample: pd.Series) -> bool:
    """True when the strings carry a UTC offset (ISO 8601 with +hh:mm or Z)."""
    s = sample.dropna().astype(str).str.strip()
    s = s[s != ""].head(50)
    return bool(len(s)) and bool(s.map(lambda v: bool(_OFFSET.search(v))).all())


def parse_naive(text: pd.Series, time_format: str | None) -> pd.Series:
    """Parse strings to naive datetimes; unparseable ones become NaT.

    Without a format we try ISO 8601 first, then let pandas infer one format from the data
    (a BMS export uses one format throughout; mixing is a corrupt file, not a feature).
    """
    text = text.astype(str).str.strip()
    if time_format:
        return pd.to_datetime(text, format=time_format, errors="coerce")
    iso = pd.to_datetime(text, format="ISO8601", errors="coerce")
    if iso.notna().mean() >= 0.5:
        return iso
    first = text[text != ""].head(1)
    if first.empty:
        return iso
    try:
        fmt = pd.tseries.api.guess_datetime_format(first.iloc[0])
    except Exception:  # noqa: BLE001 - any failure means "no format found"
        fmt = None
    if fmt:
        return pd.to_datetime(text, format=fmt, errors="coerce")
    return pd.to_datetime(text, format="mixed", errors="coerce")


def localize_naive(naive: pd.Series, tz: str, groups: pd.Series) -> tuple[pd.Series, pd.Series]:
    """Naive local times -> UTC. Returns (utc, reason) with reason set where it failed.

    Autumn: the repeated hour appears twice; within each group (a point, or the whole file
    for wide exports) the first occurrence in file order is daylight time, the second
    standard time. Spring: local times inside the skipped hour do not exist and are
    reported (`nonexistent_local_time`) rather than guessed.
    """
    reason = pd.Series(pd.NA, index=naive.index, dtype="object")
    ok = naive.notna()
    probe = naive[ok].dt.tz_localize(tz, ambiguous="NaT", nonexistent="NaT")
    nonexistent = pd.Series(False, index=naive.index)
    ambiguous = pd.Series(False, index=naive.index)
    if probe.isna().any():
        bad = probe[probe.isna()].index
        # An ambiguous time localizes when told which side; a nonexistent one never does.
        as_dst = naive[bad].dt.tz_localize(tz, ambiguous=np.ones(len(bad), bool), nonexistent="NaT")
        nonexistent[bad] = as_dst.isna().to_numpy()
        ambiguous[bad] = as_dst.notna().to_numpy()
    occurrence = pd.DataFrame({"g": groups, "t": naive}).groupby(["g", "t"], sort=False).cumcount()
    is_dst = np.where(ambiguous, occurrence == 0, False)
    utc = pd.Series(pd.NaT, index=naive.index, dtype="datetime64[ns, UTC]")
    good = ok & ~nonexistent
    loc = naive[good].dt.tz_localize(tz, ambiguous=is_dst[good.to_numpy()], nonexistent="NaT")
    utc[good] = loc.dt.tz_convert("UTC")
    reason[nonexistent] = "nonexistent_local_time"
    return utc, reason


def parse_timestamps(
    text: pd.Series, tz: str, time_format: str | None, groups: pd.Series
) -> tuple[pd.Series, pd.Series]:
    """Strings -> UTC timestamps and a per-row failure reason (NA where parsed)."""
    if has_offset(text):
        utc = pd.to_datetime(
            text.astype(str).str.strip(), utc=True, format="ISO8601", errors="coerce"
        )
        reason = pd.Series(pd.NA, index=text.index, dtype="object")
    else:
        naive = parse_naive(text, time_format)
        utc, reason = localize_naive(naive, tz, groups)
    reason = reason.mask(utc.isna() & reason.isna(), "unparseable_timestamp")
    return utc.astype("datetime64[ns, UTC]"), reason

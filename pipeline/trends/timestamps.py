"""Timestamps of BMS exports to UTC, as SQL that DuckDB runs over every value of a file.

Each value is decided on its own: one that carries an offset (ISO 8601 `+02:00`, `Z`) is that
instant; a naive one is local time of the site. Naive local time is mapped through the zone's
transitions (computed here from the IANA database for the years in the file): in autumn the
repeated hour is read as daylight time the first time it appears (in file order, per point for
long exports) and standard time the second; a local time inside the skipped spring hour does not
exist and is reported (`nonexistent_local_time`), never guessed.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable
from dataclasses import dataclass
from zoneinfo import ZoneInfo

OFFSET_PATTERN = r"(Z|[+-]\d{2}:?\d{2})$"


def sql_str(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def has_zone_directive(fmt: str | None) -> bool:
    return bool(fmt) and ("%z" in fmt or "%Z" in fmt)  # type: ignore[operator]


def guess_format(samples: Iterable[str]) -> str | None:
    """A strptime format for values that are not ISO 8601, guessed from the first such value
    (an export uses one format throughout); None when every sample is ISO or nothing fits."""
    import pandas as pd

    values = [s.strip() for s in samples if s and s.strip()]
    iso = pd.to_datetime(pd.Series(values, dtype=object), format="ISO8601", errors="coerce")
    for value in (v for v, ok in zip(values, iso.notna(), strict=True) if not ok):
        try:
            # public since pandas 2.2; pandas-stubs 2.3 does not declare it
            fmt = pd.tseries.api.guess_datetime_format(value)  # type: ignore[attr-defined]
        except Exception:  # noqa: BLE001 - any failure means "no format found"
            fmt = None
        return fmt
    return None


def parse_sql(text: str, time_format: str | None, guessed: str | None) -> tuple[str, str]:
    """SQL for (naive local timestamp, UTC instant) of the trimmed text expression `text`;
    exactly one is non-NULL where the value parses."""
    if has_zone_directive(time_format):
        return "null::timestamp", f"try_strptime({text}, {sql_str(time_format or '')})"
    # the regular expression only where an offset can be (a cheap look at the last characters)
    tail = f"right({text}, 6)"
    has_offset = (
        f"(case when suffix({text}, 'Z') or contains({tail}, '+') or contains({tail}, '-') "
        f"then regexp_matches({text}, {sql_str(OFFSET_PATTERN)}) else false end)"
    )
    if time_format:
        naive = f"try_strptime({text}, {sql_str(time_format)})"
    elif guessed:
        naive = f"coalesce(try_cast({text} as timestamp), try_strptime({text}, {sql_str(guessed)}))"
    else:
        naive = f"try_cast({text} as timestamp)"
    if time_format and not any(ch in time_format for ch in "Z+-"):
        # what such a format accepts has no offset (no Z, + or - in it): look for one only
        # where the value does not parse (the same result, without a look at every value)
        return (
            naive,
            f"case when {naive} is null and {has_offset} then try_cast({text} as timestamptz) end",
        )
    return (
        f"case when not {has_offset} then {naive} end",
        f"case when {has_offset} then try_cast({text} as timestamptz) end",
    )


@dataclass(frozen=True)
class Transition:
    """A change of the zone's UTC offset at instant `at` (naive UTC), from `before` to `after`
    seconds east of UTC. Local times in [at + min, at + max) are skipped (after > before) or
    repeated (after < before)."""

    at: dt.datetime
    before: int
    after: int

    @property
    def local_lo(self) -> dt.datetime:
        return self.at + dt.timedelta(seconds=min(self.before, self.after))

    @property
    def local_hi(self) -> dt.datetime:
        return self.at + dt.timedelta(seconds=max(self.before, self.after))

    @property
    def skips(self) -> bool:
        return self.after > self.before


def transitions(tz: str, years: Iterable[int]) -> tuple[int, list[Transition]]:
    """The offset in force before the first transition, and the transitions of `years`
    (on a 15-minute grid, the resolution of every modern zone's changes: `at` is the first
    grid instant with the new offset). The zone is read daily, and a day whose offset changed
    again every 15 minutes (a change undone within the same day would go unseen)."""
    zone = ZoneInfo(tz)
    found: list[Transition] = []
    base: int | None = None
    last: int | None = None
    for year in sorted(y for y in set(years) if 1678 <= y <= 2261):
        t0 = dt.datetime(year - 1, 12, 31)
        days = (dt.datetime(year + 1, 1, 2) - t0).days
        off = [_offset(zone, t0 + d * _DAY) for d in range(days + 1)]
        if last is not None and off[0] != last:  # changed in a year with no data of ours
            found.append(Transition(t0, last, off[0]))
        base = off[0] if base is None else base
        for d in (i for i in range(len(off) - 1) if off[i + 1] != off[i]):
            prev = off[d]
            for q in range(1, _DAY // _QUARTER + 1):  # that day again, every 15 minutes
                at = t0 + d * _DAY + q * _QUARTER
                now = _offset(zone, at)
                if now != prev:
                    found.append(Transition(at, prev, now))
                    prev = now
        last = off[-1]
    if base is None:  # no plausible year at all: every value will be quarantined anyway
        base = _offset(zone, dt.datetime.now(dt.UTC).replace(tzinfo=None))
    unique = {t.at: t for t in found}  # consecutive years' scans overlap by two days
    return base, [unique[k] for k in sorted(unique)]


_DAY = dt.timedelta(days=1)
_QUARTER = dt.timedelta(minutes=15)


def _offset(zone: ZoneInfo, utc: dt.datetime) -> int:
    """Seconds east of UTC in `zone` at the naive UTC instant `utc`."""
    delta = utc.replace(tzinfo=dt.UTC).astimezone(zone).utcoffset()
    return int(delta.total_seconds()) if delta is not None else 0


def _ts(t: dt.datetime) -> str:
    return f"timestamp '{t.isoformat(sep=' ')}'"


def _minus(naive: str, offset_s: int) -> str:
    """SQL: the instant of local time `naive` at `offset_s` east of UTC, in integer
    microseconds (exact, and ~25x cheaper than ICU's timezone('UTC', ...) per value)."""
    return f"make_timestamptz(epoch_us({naive}) - {offset_s * 1_000_000})"


def local_to_utc_sql(naive: str, occurrence: str, base: int, changes: list[Transition]) -> str:
    """SQL: the UTC instant of local time `naive`; NULL inside a skipped hour. In a repeated
    hour, `occurrence` (1 = first time this local time appears) picks the side."""
    arms = []
    offset = base
    for t in changes:
        arms.append(f"when {naive} < {_ts(t.local_lo)} then {_minus(naive, offset)}")
        if t.skips:
            arms.append(f"when {naive} < {_ts(t.local_hi)} then null")
        else:
            first, second = _minus(naive, t.before), _minus(naive, t.after)
            arms.append(
                f"when {naive} < {_ts(t.local_hi)} then "
                f"case when {occurrence} = 1 then {first} else {second} end"
            )
        offset = t.after
    return (
        f"case {' '.join(arms)} else {_minus(naive, offset)} end" if arms else _minus(naive, base)
    )


def in_windows_sql(naive: str, changes: list[Transition], skipped: bool) -> str:
    """SQL: `naive` lies in a skipped (or, with skipped=False, a repeated) local hour."""
    parts = [
        f"({naive} >= {_ts(t.local_lo)} and {naive} < {_ts(t.local_hi)})"
        for t in changes
        if t.skips == skipped
    ]
    return "(" + " or ".join(parts) + ")" if parts else "false"

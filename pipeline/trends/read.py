"""Read one raw trend export (wide or long CSV, or parquet) into validated samples.

Accounting is by record (a line of the file): every record is either kept or quarantined
with one reason, so `rows_in == rows_kept + rows_quarantined` always holds. In a wide file
an empty cell means "no reading" (multi-rate exports leave blanks); garbage in any mapped
cell quarantines the whole line, since a half-trusted line is not worth the bookkeeping.
A file that cannot be read at all raises TrendFileError naming file, line and expectation.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.site.config import SiteConfig
from pipeline.site.units import to_si
from pipeline.trends.timestamps import parse_timestamps

# a sample this far past "now" is a clock error, not a reading
FUTURE_TOLERANCE = pd.Timedelta(hours=1)
# a timestamp this far outside the bulk of the file's samples is a glitch (e.g. 1970-01-01)
SPAN_TOLERANCE = pd.Timedelta(days=2)


class TrendFileError(ValueError):
    """A raw file that cannot be read at all."""

    def __init__(self, path: Path | str, line: int | None, message: str) -> None:
        where = f"{path}, line {line}" if line else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path, self.line = str(path), line


@dataclass
class ParsedFile:
    """Samples that passed validation and the records that did not."""

    samples: pd.DataFrame  # line, point, role, ts_utc, value (SI)
    quarantine: pd.DataFrame  # line, point, raw_timestamp, raw_value, reason
    rows_in: int
    rows_kept: int
    points_found: list[str]

    @property
    def rows_quarantined(self) -> int:
        return self.rows_in - self.rows_kept


def _read_text_table(path: Path, site: SiteConfig) -> pd.DataFrame:
    raw = path.read_bytes()
    if not raw.strip():
        raise TrendFileError(path, None, "file is empty (expected a header line and data rows)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise TrendFileError(path, line, "not UTF-8 text (expected a CSV export)") from e
    delimiter = site.trends.delimiter or _sniff_delimiter(text)
    try:
        df = pd.read_csv(
            io.StringIO(text),
            sep=delimiter,
            dtype=str,
            keep_default_na=False,
            skip_blank_lines=False,
            engine="c",
        )
    except pd.errors.ParserError as e:
        raise TrendFileError(path, _line_of(str(e)), f"malformed CSV: {e}") from e
    df.columns = [str(c).strip() for c in df.columns]
    # Drop blank lines but keep line numbers true to the file (header is line 1).
    df.index = pd.RangeIndex(2, len(df) + 2, name="line")
    blank = (df == "").all(axis=1)
    df = df[~blank]
    # A last line cut short (no final newline, fewer fields than the header) is truncated.
    if len(df) and not text.endswith(("\n", "\r")):
        last = text.rstrip("\r\n").rsplit("\n", 1)[-1]
        if len(next(csv.reader([last], delimiter=delimiter), [])) < len(df.columns):
            df.attrs["truncated_line"] = int(df.index[-1])
    return df


def _sniff_delimiter(text: str) -> str:
    head = "\n".join(text.splitlines()[:20])
    try:
        return csv.Sniffer().sniff(head, delimiters=",;\t|").delimiter
    except csv.Error:
        return ","


def _line_of(message: str) -> int | None:
    m = re.search(r"line (\d+)", message)
    return int(m.group(1)) if m else None


def _read_table(path: Path, site: SiteConfig) -> pd.DataFrame:
    if not path.exists():
        raise TrendFileError(path, None, "file not found")
    if path.suffix.lower() == ".parquet":
        try:
            df = pd.read_parquet(path)
        except Exception as e:  # noqa: BLE001 - pyarrow raises many kinds
            raise TrendFileError(path, None, f"not a readable parquet file ({e})") from e
        df = df.astype(str).replace({"nan": "", "None": "", "NaT": ""})
        df.index = pd.RangeIndex(1, len(df) + 1, name="line")  # parquet: row number
        return df
    return _read_text_table(path, site)


def _require_columns(path: Path, df: pd.DataFrame, needed: list[str], what: str) -> None:
    missing = [c for c in needed if c not in df.columns]
    if missing:
        found = ", ".join(repr(c) for c in df.columns[:8])
        hint = ""
        if len(df.columns) == 1:
            hint = " — only one column was found: is the delimiter right?"
        raise TrendFileError(
            path,
            1,
            f"missing {what} column(s) {', '.join(map(repr, missing))}; found {found}{hint}",
        )


def _to_long(path: Path, df: pd.DataFrame, site: SiteConfig) -> pd.DataFrame:
    """One row per (record, point): line, point, raw_timestamp, raw_value."""
    t = site.trends
    col_role = site.column_to_role()
    if t.shape == "wide":
        _require_columns(path, df, [t.time_column], "time")
        mapped = [c for c in df.columns if c in col_role]
        if not mapped:
            want = ", ".join(repr(c) for c in col_role)
            raise TrendFileError(
                path,
                1,
                f"none of site {site.site.name!r}'s point columns ({want}) are in this file — "
                "a file of another site, or the wrong site file?",
            )
        long = df[[t.time_column, *mapped]].melt(
            id_vars=[t.time_column], var_name="point", value_name="raw_value", ignore_index=False
        )
        long = long.rename(columns={t.time_column: "raw_timestamp"})
    else:
        _require_columns(path, df, [t.time_column, t.point_column, t.value_column], "long-format")
        long = df[[t.time_column, t.point_column, t.value_column]].set_axis(
            ["raw_timestamp", "point", "raw_value"], axis=1
        )
        long["point"] = long["point"].str.strip()
        if not long["point"].isin(col_role).any():
            want = ", ".join(repr(c) for c in col_role)
            raise TrendFileError(
                path,
                2,
                f"none of the point names in this file match site {site.site.name!r}'s points "
                f"({want}) — a file of another site, or the wrong site file?",
            )
    long = long.reset_index()
    return long


def _value_reasons(raw: pd.Series) -> tuple[pd.Series, pd.Series]:
    text = raw.astype(str).str.strip()
    value = pd.to_numeric(text, errors="coerce")
    reason = pd.Series(pd.NA, index=raw.index, dtype="object")
    reason[value.isna() & (text != "") & ~text.str.lower().isin(["nan", "-nan"])] = (
        "unparseable_value"
    )
    reason[text.str.lower().isin(["nan", "-nan"]) | np.isinf(value.fillna(0))] = "non_finite_value"
    return value, reason


def read_trend_file(
    path: str | Path, site: SiteConfig, now: pd.Timestamp | None = None
) -> ParsedFile:
    """Parse and validate one export against the site file."""
    path = Path(path)
    df = _read_table(path, site)
    long = _to_long(path, df, site)
    col_role = site.column_to_role()
    wide = site.trends.shape == "wide"

    if wide:
        # Parse each line's timestamp once: its cells share it, and DST order is by line.
        per_line = long.drop_duplicates("line").set_index("line")["raw_timestamp"]
        lts, lreason = parse_timestamps(
            per_line,
            site.site.timezone,
            site.trends.time_format,
            pd.Series("row", index=per_line.index),
        )
        ts = pd.Series(lts.reindex(long["line"]).to_numpy(), index=long.index)
        ts_reason = pd.Series(lreason.reindex(long["line"]).to_numpy(), index=long.index)
    else:
        ts, ts_reason = parse_timestamps(
            long["raw_timestamp"], site.site.timezone, site.trends.time_format, long["point"]
        )
    value, v_reason = _value_reasons(long["raw_value"])
    role = long["point"].map(col_role)
    reason = ts_reason.copy()
    reason[role.isna() & reason.isna()] = "unmapped_point"
    reason = reason.fillna(v_reason)

    # Units to SI, then plausible ranges per role (site overrides the defaults).
    si = pd.Series(np.nan, index=long.index)
    for r, spec in site.points.items():
        m = role == r
        if not m.any():
            continue
        si[m] = to_si(value[m].to_numpy(), spec.unit)
        lo, hi = site.plausible_range(r)
        out = m & si.notna() & ((si < lo) | (si > hi))
        reason[out & reason.isna()] = "out_of_range"

    truncated = df.attrs.get("truncated_line")
    if truncated is not None:
        reason[long["line"] == truncated] = "truncated_line"

    now = now if now is not None else pd.Timestamp.now(tz="UTC")
    reason[(ts > now + FUTURE_TOLERANCE) & reason.isna()] = "timestamp_in_future"
    good_ts = ts[reason.isna() & ts.notna()]
    if len(good_ts) > 20:
        # Robust span: the bulk (interquartile range) stretched well past both ends, so a
        # regular file keeps its first and last samples but a clock glitch stands out.
        q1: pd.Timestamp = good_ts.quantile(0.25)  # type: ignore[assignment]
        q3: pd.Timestamp = good_ts.quantile(0.75)  # type: ignore[assignment]
        reach = 2 * (q3 - q1) + SPAN_TOLERANCE
        outside = (ts < q1 - reach) | (ts > q3 + reach)
        reason[outside & reason.isna()] = "timestamp_outside_file_span"

    empty = long["raw_value"].astype(str).str.strip() == ""
    long = long.assign(role=role, ts_utc=ts, value=si, reason=reason, empty=empty)

    if wide:
        long = _wide_line_policy(long)
    else:
        long.loc[long["empty"] & long["reason"].isna(), "reason"] = "missing_value"
    long = _duplicates(long, wide)

    bad = long["reason"].notna()
    rows_in = int(long["line"].nunique())
    quarantine = _quarantine_records(long[bad], wide)
    kept = long[~bad & ~long["empty"]]
    samples = kept[["line", "point", "role", "ts_utc", "value"]].reset_index(drop=True)
    return ParsedFile(
        samples=samples,
        quarantine=quarantine,
        rows_in=rows_in,
        rows_kept=rows_in - len(quarantine),
        points_found=sorted(set(long["point"]) & set(col_role)),
    )


def _wide_line_policy(long: pd.DataFrame) -> pd.DataFrame:
    """A wide line is quarantined whole if any mapped cell is bad, or if all cells are empty."""
    first_reason = long.dropna(subset=["reason"]).groupby("line")["reason"].first()
    all_empty = long.groupby("line")["empty"].all()
    line_reason = first_reason.reindex(all_empty.index)
    line_reason = line_reason.mask(line_reason.isna() & all_empty, "missing_value")
    long["reason"] = long["line"].map(line_reason)
    return long


def _duplicates(long: pd.DataFrame, wide: bool) -> pd.DataFrame:
    """Repeated (point, timestamp): identical repeats are `duplicate`, differing ones all
    `duplicate_conflict` (we cannot know which reading is true)."""
    live = long[long["reason"].isna() & ~long["empty"]]
    if wide:
        # compare whole lines: same timestamp with the same values is a repeat
        sig = (
            live.sort_values("point")
            .groupby("line")
            .agg(
                ts=("ts_utc", "first"), values=("value", lambda v: tuple(np.round(v.to_numpy(), 9)))
            )
        )
        dup = sig.duplicated("ts", keep=False)
        if dup.any():
            d = sig[dup]
            n_distinct = d.groupby("ts")["values"].transform("nunique")
            conflict = d.index[n_distinct > 1]
            repeat = d[n_distinct == 1].index[d[n_distinct == 1].duplicated("ts", keep="first")]
            long.loc[long["line"].isin(conflict), "reason"] = "duplicate_conflict"
            long.loc[long["line"].isin(repeat), "reason"] = "duplicate"
        return long
    key = ["point", "ts_utc"]
    dup = live.duplicated(key, keep=False)
    if dup.any():
        d = live[dup]
        n_distinct = d.groupby(key)["value"].transform(lambda v: v.round(9).nunique())
        long.loc[d.index[n_distinct > 1], "reason"] = "duplicate_conflict"
        same = d[n_distinct == 1]
        long.loc[same.index[same.duplicated(key, keep="first")], "reason"] = "duplicate"
    return long


def _quarantine_records(bad: pd.DataFrame, wide: bool) -> pd.DataFrame:
    cols = ["line", "point", "raw_timestamp", "raw_value", "reason"]
    if not wide:
        return bad[cols].reset_index(drop=True)
    # one record per line; every cell of it is kept in raw_value for the audit trail
    if bad.empty:
        return pd.DataFrame(columns=cols)
    bad = bad.assign(cell=bad["point"] + "=" + bad["raw_value"].astype(str))
    per_line = bad.groupby("line", sort=True).agg(
        raw_timestamp=("raw_timestamp", "first"),
        raw_value=("cell", "; ".join),
        reason=("reason", "first"),
    )
    per_line["point"] = "*"
    return per_line.reset_index()[cols]

"""A corpus of bad exports: each gets one clear error, or quarantine with counts that add up."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.site.config import SiteFileError, load_site
from pipeline.trends.read import TrendFileError, read_trend_file
from tests.trend_files import wide_frame, wide_site, write_parquet, write_wide

_READ_FROM: dict[int, Path] = {}  # which file each parsed result came from, for _adds_up


def _read(path: Path, site):
    pf = read_trend_file(path, site)
    _READ_FROM[id(pf)] = path
    return pf


def _parse(tmp_path: Path, df: pd.DataFrame, **site_kw):
    site = load_site(wide_site(tmp_path, **site_kw))
    return _read(write_wide(tmp_path, df), site)


def _data_lines(path: Path) -> list[int]:
    """The file's own data lines (1-based, as an editor numbers them), counted here and not by
    the reader: every line after the header that is not blank."""
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return list(range(2, pq.ParquetFile(path).metadata.num_rows + 2))
    text = path.read_bytes().decode("utf-8-sig")
    lines = text.splitlines()
    return [i + 1 for i, line in enumerate(lines) if i > 0 and line.strip()]


def _adds_up(pf) -> None:
    """rows in = kept + quarantined, where rows in is the file's own line count (counted
    independently: `rows_quarantined` is rows_in - rows_kept by construction)."""
    lines = _data_lines(_READ_FROM[id(pf)])
    assert pf.rows_in == len(lines), (pf.rows_in, len(lines))
    assert pf.rows_in == pf.rows_kept + pf.rows_quarantined
    assert len(pf.quarantine) == pf.rows_quarantined
    assert pf.quarantine["reason"].notna().all()
    # every quarantined record names a real data line, and a line is kept or quarantined
    assert set(pf.quarantine["line"]) <= set(lines)
    assert set(pf.samples["line"]) <= set(lines)
    kept_lines = set(pf.samples["line"]) - set(pf.quarantine["line"])
    assert len(kept_lines) <= pf.rows_kept <= len(set(pf.samples["line"]))


def test_clean_wide_file_keeps_every_row(tmp_path: Path) -> None:
    pf = _parse(tmp_path, wide_frame())
    assert (pf.rows_in, pf.rows_kept, pf.rows_quarantined) == (96, 96, 0)
    zone = pf.samples[pf.samples["role"] == "zone_temp"]["value"]
    assert zone.iloc[0] == pytest.approx((72 - 32) * 5 / 9)  # °F -> °C
    load = pf.samples[pf.samples["role"] == "hvac_load"]["value"]
    assert load.iloc[0] == pytest.approx(-2000.0)  # kW -> W


def test_truncated_file_quarantines_the_cut_line(tmp_path: Path) -> None:
    site = load_site(wide_site(tmp_path))
    p = write_wide(tmp_path, wide_frame(periods=10))
    text = p.read_text()
    p.write_text(text[: text.rstrip("\n").rfind(",")])  # cut the last line mid-way, no newline
    pf = _read(p, site)
    _adds_up(pf)
    assert pf.rows_in == 10 and pf.rows_quarantined == 1
    assert pf.quarantine["reason"].tolist() == ["truncated_line"]
    assert pf.quarantine["line"].tolist() == [11]


def test_wrong_declared_delimiter_is_one_clear_error(tmp_path: Path) -> None:
    site = load_site(wide_site(tmp_path, extra_trends='delimiter = ","'))
    p = write_wide(tmp_path, wide_frame(), sep=";")
    with pytest.raises(TrendFileError) as e:
        read_trend_file(p, site)
    msg = str(e.value)
    assert str(p) in msg and "line 1" in msg and "'Time'" in msg and "delimiter" in msg


def test_semicolon_file_is_sniffed_when_no_delimiter_is_declared(tmp_path: Path) -> None:
    pf = _parse(tmp_path, wide_frame())
    site = load_site(wide_site(tmp_path))
    pf2 = _read(write_wide(tmp_path, wide_frame(), name="semi.csv", sep=";"), site)
    assert pf2.rows_kept == pf.rows_kept == 96


def test_missing_time_column(tmp_path: Path) -> None:
    with pytest.raises(TrendFileError, match=r"line 1: missing time column\(s\) 'Time'"):
        _parse(tmp_path, wide_frame().rename(columns={"Time": "Date"}))


def test_unit_of_the_wrong_quantity_in_the_site_file(tmp_path: Path) -> None:
    with pytest.raises(SiteFileError) as e:
        load_site(wide_site(tmp_path, zone_unit="cfm"))
    assert "site.toml" in str(e.value) and "points.zone_temp.unit" in str(e.value)


def test_values_in_another_unit_than_declared_go_to_quarantine(tmp_path: Path) -> None:
    # declared °C, logged in °F: 72 "°C" is no zone temperature
    pf = _parse(tmp_path, wide_frame(), zone_unit="degC")
    _adds_up(pf)
    assert pf.rows_quarantined == 96
    assert set(pf.quarantine["reason"]) == {"out_of_range"}


def test_duplicate_timestamps_with_different_values(tmp_path: Path) -> None:
    df = wide_frame(periods=8)
    dup = df.iloc[[3]].copy()
    dup["ZN-T"] = "99"  # a conflicting reading of the same instant
    same = df.iloc[[5]].copy()  # an identical repeat
    pf = _parse(tmp_path, pd.concat([df, dup, same]))
    _adds_up(pf)
    reasons = pf.quarantine["reason"].value_counts().to_dict()
    assert reasons == {"duplicate_conflict": 2, "duplicate": 1}
    assert pf.rows_in == 10 and pf.rows_kept == 7


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        ("nan", "non_finite_value"),
        ("inf", "non_finite_value"),
        ("-inf", "non_finite_value"),
        ("n/a", "unparseable_value"),
        ("72,5", "unparseable_value"),
        ("ERR", "unparseable_value"),
    ],
)
def test_nan_inf_and_text_values(tmp_path: Path, bad: str, reason: str) -> None:
    df = wide_frame(periods=6)
    df.loc[2, "OA-T"] = bad
    site = load_site(wide_site(tmp_path))
    pf = _read(write_wide(tmp_path, df, sep="\t"), site)
    _adds_up(pf)
    assert pf.quarantine["reason"].tolist() == [reason]
    assert pf.quarantine["line"].tolist() == [4]
    assert f"OA-T={bad}" in pf.quarantine["raw_value"].iloc[0]


def test_empty_cells_are_no_reading_not_an_error(tmp_path: Path) -> None:
    df = wide_frame(periods=6)
    df.loc[1, "SOL"] = ""
    df.loc[2, ["ZN-T", "OA-T", "SOL", "OCC", "LOAD"]] = ""
    pf = _parse(tmp_path, df)
    _adds_up(pf)
    assert pf.quarantine["reason"].tolist() == ["missing_value"]  # the all-empty line only
    assert len(pf.samples[pf.samples["role"] == "solar"]) == 4


def test_daylight_saving_autumn_file(tmp_path: Path) -> None:
    # naive local time: 01:00-01:45 appears twice on 2024-11-03 in New York
    local = pd.date_range(
        "2024-11-03 00:00", "2024-11-03 03:45", freq="15min", tz="America/New_York"
    )
    df = wide_frame(periods=len(local))
    df["Time"] = local.tz_localize(None).strftime("%m/%d/%Y %H:%M")
    assert df["Time"].duplicated().sum() == 4
    pf = _parse(tmp_path, df)
    _adds_up(pf)
    assert pf.rows_quarantined == 0
    ts = pf.samples[pf.samples["role"] == "zone_temp"]["ts_utc"]
    assert ts.is_unique and (ts.diff().dropna() == pd.Timedelta("15min")).all()
    assert ts.iloc[0] == pd.Timestamp("2024-11-03 04:00", tz="UTC")


def test_daylight_saving_spring_file(tmp_path: Path) -> None:
    # the hour 02:00-02:59 does not exist on 2024-03-10; a correct export skips it
    local = pd.date_range(
        "2024-03-10 00:00", "2024-03-10 05:00", freq="15min", tz="America/New_York"
    )
    df = wide_frame(periods=len(local))
    df["Time"] = local.tz_localize(None).strftime("%m/%d/%Y %H:%M")
    bogus = df.iloc[[8]].copy()
    bogus["Time"] = "03/10/2024 02:30"  # a clock that did not spring forward
    pf = _parse(tmp_path, pd.concat([df, bogus]))
    _adds_up(pf)
    assert pf.quarantine["reason"].tolist() == ["nonexistent_local_time"]
    ts = pf.samples[pf.samples["role"] == "zone_temp"]["ts_utc"].sort_values()
    assert (ts.diff().dropna() == pd.Timedelta("15min")).all()


def test_empty_file(tmp_path: Path) -> None:
    site = load_site(wide_site(tmp_path))
    p = tmp_path / "empty.csv"
    p.write_text("")
    with pytest.raises(TrendFileError, match=r"empty\.csv: file is empty"):
        read_trend_file(p, site)


def test_file_of_a_different_site(tmp_path: Path) -> None:
    other = wide_frame().rename(
        columns={"ZN-T": "RM204-T", "OA-T": "OAT", "SOL": "PYR", "OCC": "PC", "LOAD": "KW"}
    )
    with pytest.raises(TrendFileError, match="another site"):
        _parse(tmp_path, other)


def test_timestamps_in_the_future_or_outside_the_files_span(tmp_path: Path) -> None:
    df = wide_frame(periods=50)
    df.loc[10, "Time"] = "01/01/1970 00:00"  # a controller that lost its clock
    df.loc[20, "Time"] = "06/03/2099 00:00"
    df.loc[30, "Time"] = "31/31/2024 99:99"
    pf = _parse(tmp_path, df)
    _adds_up(pf)
    assert dict(zip(pf.quarantine["line"], pf.quarantine["reason"], strict=True)) == {
        12: "timestamp_outside_file_span",
        22: "timestamp_in_future",
        32: "unparseable_timestamp",
    }


def test_long_file_with_unknown_points_and_offsets(tmp_path: Path) -> None:
    from tests.trend_files import LONG_SITE, write_site

    site = load_site(write_site(tmp_path, LONG_SITE))
    rows = [
        ("2024-06-03T00:00:00-04:00", "RM1.ZN-T", "72.0"),
        ("2024-06-03T00:07:00-04:00", "RM1.ZN-T", "72.5"),
        ("2024-06-03T00:00:00-04:00", "AHU9.FAN", "1"),  # a point the site file does not map
        ("2024-06-03T00:00:00-04:00", "OAT", "hot"),
    ]
    p = tmp_path / "long.csv"
    pd.DataFrame(rows, columns=["timestamp", "point", "value"]).to_csv(p, index=False)
    pf = _read(p, site)
    _adds_up(pf)
    assert pf.rows_in == 4 and pf.rows_kept == 2
    assert sorted(pf.quarantine["reason"]) == ["unmapped_point", "unparseable_value"]
    assert pf.samples["ts_utc"].iloc[0] == pd.Timestamp("2024-06-03 04:00", tz="UTC")


def test_bad_site_files_name_file_and_key(tmp_path: Path) -> None:
    base = wide_site(tmp_path).read_text()
    cases = {
        "missing role": (
            base.replace('occupancy    = { column = "OCC",   unit = "count" }\n', ""),
            "points: missing role(s) occupancy",
        ),
        "unknown unit": (base.replace('"W/m2"', '"lux"'), "points.solar.unit: unknown unit 'lux'"),
        "bad date": (base + '[[regimes]]\nname = "x"\nstart = "2024-13-45"\n', "regimes.0.start"),
        "bad zone": (
            base.replace("America/New_York", "Mars/Olympus"),
            "site.timezone: unknown time zone",
        ),
        "bad toml": (base + "[[[", "not valid TOML"),
        "one column, two roles": (
            base.replace('column = "OA-T"', 'column = "ZN-T"'),
            "points.zone_temp.column and points.outdoor_temp.column are both 'ZN-T' "
            "(a column plays one role)",
        ),
        "unknown conflict policy": (
            base.replace("[points]", 'on_conflict = "last_file"\n[points]'),
            "trends.on_conflict: Input should be 'quarantine' or 'newest_file'",
        ),
    }
    for what, (text, expected) in cases.items():
        p = tmp_path / f"{what.replace(' ', '_')}.toml"
        p.write_text(text)
        with pytest.raises(SiteFileError) as e:
            load_site(p)
        assert str(p) in str(e.value) and expected in str(e.value), (what, str(e.value))


# ---- timestamps decided per value, and a floor -------------------------------------------

LOCAL = pd.date_range("2024-06-03 00:00", periods=96, freq="15min", tz="America/New_York")


def _with_offsets(n: int, suffix: str) -> list[str]:
    """The first n steps written with an explicit offset, the rest as naive local time."""
    utc = LOCAL.tz_convert("UTC")
    stamped = [
        (utc[i].strftime("%Y-%m-%dT%H:%M:%SZ") if suffix == "Z" else LOCAL[i].isoformat())
        for i in range(n)
    ]
    return stamped + list(LOCAL[n:].strftime("%Y-%m-%d %H:%M:%S"))


TIMESTAMP_CASES = [
    # (what, Time column, extra [trends] keys, {line: reason} expected in quarantine)
    ("offsets, then naive local time", _with_offsets(60, "-04:00"), "", {}),
    ("naive local time after Z", _with_offsets(10, "Z"), "", {}),
    # a declared format: a value with an offset is still that instant (a format without
    # Z, + or - looks for offsets only where the format does not parse)
    (
        "a declared format, offsets first",
        _with_offsets(60, "-04:00")[:60] + list(LOCAL[60:].strftime("%m/%d/%Y %H:%M")),
        'time_format = "%m/%d/%Y %H:%M"',
        {},
    ),
    (
        "a declared format with dashes, Z first",
        _with_offsets(10, "Z"),
        'time_format = "%Y-%m-%d %H:%M:%S"',
        {},
    ),
    (
        "a file dated 1970",
        list(pd.date_range("1970-01-01", periods=96, freq="15min").strftime("%m/%d/%Y %H:%M")),
        "",
        {line: "timestamp_implausible" for line in range(2, 98)},
    ),
    (
        "a floor set by the site file",
        list(LOCAL.strftime("%m/%d/%Y %H:%M")),
        "min_timestamp = 2024-06-03T12:00:00",  # UTC: 08:00 in New York
        {line: "timestamp_implausible" for line in range(2, 2 + 32)},
    ),
]


@pytest.mark.parametrize(
    ("times", "extra", "expected"),
    [c[1:] for c in TIMESTAMP_CASES],
    ids=[c[0] for c in TIMESTAMP_CASES],
)
def test_timestamps_are_read_per_value(
    tmp_path: Path, times: list[str], extra: str, expected: dict[int, str]
) -> None:
    df = wide_frame().assign(Time=times)
    pf = _parse(tmp_path, df, extra_trends=extra)
    _adds_up(pf)
    assert dict(zip(pf.quarantine["line"], pf.quarantine["reason"], strict=True)) == expected
    ts = pf.samples[pf.samples["role"] == "zone_temp"]["ts_utc"]
    if not expected:  # every step read at its true instant: one clock, 15 minutes apart
        assert ts.iloc[0] == pd.Timestamp("2024-06-03 04:00", tz="UTC")
        assert (ts.diff().dropna() == pd.Timedelta("15min")).all()


# ---- a file that cannot be read at all: one line naming the file (and the line) ------------


def _directory(tmp: Path) -> Path:
    (tmp / "exports").mkdir()
    return tmp / "exports"


def _epoch_csv(tmp: Path) -> Path:
    df = wide_frame(periods=4).assign(Time=[str(1717372800 + 900 * i) for i in range(4)])
    return write_wide(tmp, df)


def _epoch_parquet(tmp: Path) -> Path:
    df = wide_frame(periods=4).assign(Time=[1717372800 + 900 * i for i in range(4)])
    df = df.astype({c: float for c in ["ZN-T", "OA-T", "SOL", "OCC", "LOAD"]})
    return write_parquet(tmp, df)


def _extra_field(tmp: Path) -> Path:
    p = write_wide(tmp, wide_frame(periods=6))
    lines = p.read_text().splitlines()
    lines[3] += ",7"
    p.write_text("\n".join(lines) + "\n")
    return p


def _latin1(tmp: Path) -> Path:
    p = write_wide(tmp, wide_frame(periods=6))
    data = p.read_bytes().split(b"\n")
    data[2] = data[2].replace(b"0", b"\xb0", 1)  # a degree sign in Latin-1
    p.write_bytes(b"\n".join(data))
    return p


REFUSALS = [
    # (what, file builder, extra [trends] keys, the message after "<file>")
    ("a directory", _directory, "", ": is a directory (expected a CSV or parquet file)"),
    (
        "the wrong time_format",
        lambda t: write_wide(t, wide_frame(periods=4)),
        'time_format = "%Y-%m-%d %H:%M:%S"',
        ", line 2: no value of time column 'Time' is a timestamp (first: '06/03/2024 00:00'; "
        "expected format '%Y-%m-%d %H:%M:%S')",
    ),
    (
        "epoch seconds",
        _epoch_csv,
        "",
        ", line 2: no value of time column 'Time' is a timestamp (first: '1717372800'; "
        "expected ISO 8601 or one consistent date-time format)",
    ),
    (
        "an int64 time column in parquet",
        _epoch_parquet,
        "",
        ", line 1: no value of time column 'Time' is a timestamp (first: '1717372800'; "
        "expected ISO 8601 or one consistent date-time format)",
    ),
    (
        "a line with an extra field",
        _extra_field,
        "",
        ", line 4: malformed CSV: Expected Number of Columns: 6 Found: 7",
    ),
    ("not UTF-8", _latin1, "", ", line 3: not UTF-8 text (expected a CSV export)"),
]


@pytest.mark.parametrize(
    ("build", "extra", "message"), [c[1:] for c in REFUSALS], ids=[c[0] for c in REFUSALS]
)
def test_a_file_that_cannot_be_read_is_one_clear_error(
    tmp_path: Path, build, extra: str, message: str
) -> None:
    site = load_site(wide_site(tmp_path, extra_trends=extra))
    path = build(tmp_path)
    with pytest.raises(TrendFileError) as e:
        read_trend_file(path, site)
    assert str(e.value) == f"{path}{message}"


# ---- line numbers and parquet ------------------------------------------------------------


def test_line_numbers_stay_true_across_empty_lines(tmp_path: Path) -> None:
    site = load_site(wide_site(tmp_path))
    df = wide_frame(periods=6)
    df.loc[4, "OA-T"] = "ERR"
    p = write_wide(tmp_path, df)
    lines = p.read_text().splitlines()
    # two empty lines, a line of blanks, and an empty line at the end
    p.write_text("\n".join(lines[:2] + ["", "", *lines[2:4], "   ", *lines[4:]]) + "\n\n")
    pf = _read(p, site)
    _adds_up(pf)
    assert pf.rows_in == 6 and pf.quarantine["line"].tolist() == [9]  # 6 + 3 blank lines
    assert p.read_text().splitlines()[8].startswith(df.loc[4, "Time"])


@pytest.mark.parametrize("final_cr", [True, False])
def test_a_cr_only_file_reads_with_true_line_numbers(tmp_path: Path, final_cr: bool) -> None:
    """An old Mac export (CR alone ends each line), with empty lines, and with or without a
    CR after the last line: it was a traceback, and its line numbers were off."""
    site = load_site(wide_site(tmp_path))
    df = wide_frame(periods=6)
    df.loc[4, "OA-T"] = "ERR"
    lines = write_wide(tmp_path, df).read_text().splitlines()
    body = "\r".join(lines[:2] + ["", "", *lines[2:4], "   ", *lines[4:]])
    p = tmp_path / "mac.csv"
    p.write_bytes((body + ("\r" if final_cr else "")).encode())
    pf = _read(p, site)
    assert pf.rows_in == 6 and pf.rows_kept == 5
    assert pf.quarantine["line"].tolist() == [9]  # 6 + 3 blank lines, as with LF
    assert p.read_bytes().split(b"\r")[8].decode().startswith(df.loc[4, "Time"])


def test_parquet_with_typed_timestamps(tmp_path: Path) -> None:
    site = load_site(wide_site(tmp_path))
    naive = wide_frame(periods=8).assign(Time=pd.date_range("2024-06-03", periods=8, freq="15min"))
    aware = naive.assign(Time=naive["Time"].dt.tz_localize("America/New_York"))
    for name, df in {"naive.parquet": naive, "aware.parquet": aware}.items():
        pf = _read(write_parquet(tmp_path, df, name), site)
        assert (pf.rows_in, pf.rows_kept) == (8, 8), name
        first = pf.samples[pf.samples["role"] == "zone_temp"]["ts_utc"].iloc[0]
        assert first == pd.Timestamp("2024-06-03 04:00", tz="UTC"), name

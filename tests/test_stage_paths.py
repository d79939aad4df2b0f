"""A clean wide file in time order (nearly every export) is staged by a short path: _checked
and _staged stay views, and the next record is the next line. It must stage exactly what the
general path stages, and any file it does not describe must take the general path."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.site.config import load_site
from pipeline.trends import source, stage
from pipeline.trends.warehouse import memory_connection
from tests.trend_files import wide_frame, wide_site, write_wide


def _staged(path: Path, site_path: Path, general: bool, monkeypatch: pytest.MonkeyPatch):
    """(in_order, rows_in, rows_kept, the raw_records rows, the quarantined lines, the
    raw_long rows of the sparse cells)."""
    site = load_site(site_path)
    with monkeypatch.context() as m:
        if general:
            m.setattr(stage, "_stage_in_order", lambda *a: None)
        with memory_connection() as con:
            st = stage.stage(con, source.inspect(path, None), site)
            records = con.execute(
                f"select * from ({stage.records_sql(st, 'x', 1)}) order by line"
            ).fetchall()
            quarantined = con.execute(
                f"select line, reason from ({stage.quarantine_sql(st, 'x', str(path))}) "
                "as q(a, b, c, line, d, e, f, reason, g) order by line"
            ).fetchall()
            long = stage.long_samples_sql(st, "x", 1)
            samples = con.execute(f"{long} order by all").fetchall() if long else []
    return st.in_order, st.rows_in, st.rows_kept, records, quarantined, samples


# a day of 1-minute records across autumn's repeated hour (naive local time, in file order)
AUTUMN = wide_frame("2024-11-03 00:00", periods=1440, freq="1min")
AUTUMN = AUTUMN.assign(
    Time=pd.date_range("2024-11-03 04:00", periods=1440, freq="1min", tz="UTC")
    .tz_convert("America/New_York")
    .strftime("%m/%d/%Y %H:%M")
)


def _set(rows: list[int], column: str, text: str):
    """The frame with `text` in `column` at `rows`."""
    return lambda df: df.assign(**{column: df[column].where(~df.index.isin(rows), text)})


def _blank_after(row: int):
    """A line of empty cells after `row` (a blank record: not a record at all)."""
    return lambda df: pd.concat(
        [df.iloc[: row + 1], df.iloc[[0]].assign(**{c: "" for c in df}), df.iloc[row + 1 :]]
    )


SHORT = {
    "clean": lambda df: df,
    "autumn repeated hour": lambda df: AUTUMN,
    "offsets": lambda df: df.assign(
        Time=pd.date_range("2024-06-03 04:00", periods=96, freq="15min", tz="UTC")
        .tz_convert("-04:00")
        .strftime("%Y-%m-%dT%H:%M:%S%z")
    ),
    "garbage in a cell": _set([7], "OCC", "x"),
    "out of range, twice in a row": _set([7, 8], "LOAD", "9e9"),
    "the first and the last record bad": _set([0, 95], "ZN-T", "hot"),
    "a record before the floor": _set([50], "Time", "01/01/1970 00:00"),
    "a record outside the span": _set([95], "Time", "06/03/2025 00:00"),
    "a blank line": _blank_after(10),
    "a blank line before a bad record": lambda df: _blank_after(10)(_set([11], "OA-T", "?")(df)),
    # a cell some records leave empty (multi-rate exports): that cell sample by sample
    "an empty cell": _set([7], "SOL", ""),
    "empty cells in a row, the last one's too": _set([7, 8, 95], "SOL", ""),
    "an empty cell beside a bad record": lambda df: _set([20], "OCC", "")(
        _set([21], "LOAD", "x")(df)
    ),
    "two rates": lambda df: df.assign(OCC=df["OCC"].where(df.index % 3 == 0, "")),
}


@pytest.mark.parametrize("change", SHORT.values(), ids=SHORT.keys())
def test_the_short_path_stages_what_the_general_path_stages(
    tmp_path: Path, change, monkeypatch: pytest.MonkeyPatch
) -> None:
    site = wide_site(tmp_path)
    frame = change(wide_frame())
    path = write_wide(tmp_path, frame)
    short = _staged(path, site, general=False, monkeypatch=monkeypatch)
    general = _staged(path, site, general=True, monkeypatch=monkeypatch)
    assert short[0] is True and general[0] is False
    assert short[1:] == general[1:]
    assert short[2] == len(short[3]) > 0.9 * len(frame)
    # a sparse cell's samples: each with the instant of the next sample of its own
    for role in {r[3] for r in short[5]}:
        mine = [r for r in short[5] if r[3] == role]
        assert [r[6] for r in mine[:-1]] == [r[4] for r in mine[1:]] and mine[-1][6] is None
    # next_ts is the next kept record's instant, the last one's NULL
    assert [r[4] for r in short[3][:-1]] == [r[3] for r in short[3][1:]]
    assert short[3][-1][4] is None


GENERAL = {
    "two records out of time order": lambda df: df.iloc[[0, 2, 1] + list(range(3, len(df)))],
    "an instant twice": lambda df: pd.concat([df.iloc[:5], df.iloc[4:]]),
}


@pytest.mark.parametrize("change", GENERAL.values(), ids=GENERAL.keys())
def test_any_other_file_takes_the_general_path(
    tmp_path: Path, change, monkeypatch: pytest.MonkeyPatch
) -> None:
    site = wide_site(tmp_path)
    path = write_wide(tmp_path, change(wide_frame()))
    in_order, *_ = _staged(path, site, general=False, monkeypatch=monkeypatch)
    assert in_order is False


@pytest.mark.parametrize("out_of_range", [False, True])
def test_a_quarantined_record_keeps_its_texts_as_written(
    tmp_path: Path, out_of_range: bool
) -> None:
    """The read keeps the texts of the records where something does not parse; a quarantined
    record whose every text parsed (out of range) has them read again from the file. Either
    way the quarantine has its raw timestamp and cells exactly as written."""
    df = wide_frame()
    df.loc[9, ["SOL", "OCC"]] = ["sunny", ""]
    df.loc[11, "Time"] = "yesterday"
    lines = [11, 13]
    if out_of_range:
        df.loc[3, ["Time", "ZN-T", "OA-T"]] = [" 06/03/2024 00:45 ", "150.00", "+1e2"]  # too hot
        lines = [5, 11, 13]
    path = write_wide(tmp_path, df)
    with memory_connection() as con:
        st = stage.stage(con, source.inspect(path, None), load_site(wide_site(tmp_path)))
        rows = con.execute(
            f"select line, raw_timestamp, raw_value from ({stage.quarantine_sql(st, 'x', 'p')}) "
            "as q(a, b, c, line, d, raw_timestamp, raw_value, e, f) order by line"
        ).fetchall()
    assert st.in_order and st.texts == ("_text" if out_of_range else "_rec")

    def cells(i: int) -> str:  # the mapped cells as the quarantine lists them
        return "; ".join(f"{c}={df.loc[i, c]}" for c in ["ZN-T", "OA-T", "SOL", "OCC", "LOAD"])

    assert rows == [(line, df.loc[line - 2, "Time"], cells(line - 2)) for line in lines]

"""The drift story's pure pieces: its site file, the daily batches, the verdicts and the page.
The story itself runs a Dagster daemon for minutes (`thermopilot story drift`,
benchmarks/bench_drift_story.py); these hold what it is built from."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest

from pipeline.deploy.drift import changepoint_boundary
from pipeline.deploy.drift_story import (
    STORY_DRIFT,
    StoryResult,
    daily_batches,
    story_site_text,
    timeline_markdown,
    timeline_png,
)
from pipeline.paths import PROJECT_ROOT
from pipeline.site.config import load_site


def test_the_story_site_file_does_not_declare_the_change(tmp_path: Path) -> None:
    base = (PROJECT_ROOT / "sites" / "virtual_office.toml").read_text()
    assert "[[regimes]]" in base  # the shipped site declares it; the story's must not
    path = tmp_path / "story.toml"
    path.write_text(story_site_text(base))
    cfg = load_site(path)
    assert cfg.regimes == []
    assert cfg.drift.model_dump() == STORY_DRIFT
    assert cfg.model.tune.trials == 0 and cfg.model.fit == {}  # the defaults a site gets
    assert (
        cfg.site.name == "virtual-office"
        and cfg.comfort == load_site(PROJECT_ROOT / "sites" / "virtual_office.toml").comfort
    )


def _long_log(path: Path, days: list[str]) -> None:
    rows = ["timestamp,point,value"]
    for d in days:
        for hh in ("00:00:00", "12:30:00", "23:59:00"):
            rows += [f"{d} {hh},RM-101.ZN-T,72.1", f"{d} {hh},WX.OA-T,80"]
    path.write_text("\n".join(rows) + "\n")


def test_daily_batches_keep_every_row_once_and_cut_at_local_midnight(tmp_path: Path) -> None:
    june = tmp_path / "june.csv"
    july = tmp_path / "july.csv"
    _long_log(june, ["2025-06-29", "2025-06-30"])
    _long_log(july, ["2025-07-01", "2025-07-02", "2025-07-03"])
    batches = daily_batches([june, july], dt.date(2025, 7, 1), tmp_path / "out")
    assert [b.label for b in batches] == [
        "2025-06-29 .. 2025-06-30",
        "2025-07-01",
        "2025-07-02",
        "2025-07-03",
    ]
    lines = [len(b.path.read_text().splitlines()) - 1 for b in batches]
    assert lines == [12, 6, 6, 6]  # the files' own lines: 30 rows in, 30 out
    assert "2025-07-02 23:59:00" in batches[2].path.read_text()
    assert "2025-07-03" not in batches[2].path.read_text()


def _result(**kw) -> StoryResult:
    base = dict(
        change="2025-07-01",
        settings=STORY_DRIFT | {"sensor_interval_s": 10},
        boundary="2025-07-02",
        changepoint="2025-07-01",
        retrain_runs=1,
        ingest_runs_per_batch={"a.csv": 1, "b.csv": 1},
        old_mae_c=0.50,
        new_mae_c=0.25,
        residuals=[
            {"date": "2025-06-30", "mae_c": 0.2, "ratio": 1.0},
            {"date": "2025-07-01", "mae_c": 0.4, "ratio": 2.0},
        ],
        events=[{"at_s": 3.0, "event": "batch landed", "detail": "a.csv"}],
        runs=[
            {
                "run_id": "0123456789",
                "job": "model_retrain_job",
                "trigger": "sensor residual_drift_sensor",
                "status": "SUCCESS",
                "seconds": 40.0,
                "what": "from 2025-07-02",
            }
        ],
    )
    return StoryResult(**(base | kw))


def test_the_story_holds_when_every_promise_holds() -> None:
    r = _result()
    assert r.boundary_error_days == 1 and r.mae_ratio == pytest.approx(0.5)
    assert all(held for _, held, _ in r.verdicts())


@pytest.mark.parametrize(
    ("change", "promise"),
    [
        ({"boundary": "2025-07-04"}, "boundary within 2 days of the change"),  # 3 days late
        ({"boundary": "2025-06-28"}, "boundary within 2 days of the change"),  # 3 days early
        ({"retrain_runs": 0}, "one retrain requested, by the sensor"),
        ({"boundary": None}, "boundary within 2 days of the change"),
        ({"retrain_runs": 2}, "one retrain requested, by the sensor"),
        ({"new_mae_c": 0.31}, "new model MAE <= 0.6 x old on the new regime's test days"),
        ({"new_mae_c": None}, "new model MAE <= 0.6 x old on the new regime's test days"),
        ({"ingest_runs_per_batch": {"a.csv": 2, "b.csv": 1}}, "every batch ingested exactly once"),
        ({"ingest_runs_per_batch": {"a.csv": 0, "b.csv": 1}}, "every batch ingested exactly once"),
        ({"ingest_runs_per_batch": {}}, "every batch ingested exactly once"),
    ],
)
def test_each_promise_fails_on_its_own(change: dict, promise: str) -> None:
    failed = [p for p, held, _ in _result(**change).verdicts() if not held]
    assert failed == [promise]


def test_the_no_change_story_holds_only_without_a_retrain() -> None:
    quiet = _result(change=None, boundary=None, retrain_runs=0, old_mae_c=None, new_mae_c=None)
    assert [(p, h) for p, h, _ in quiet.verdicts()] == [
        ("every batch ingested exactly once", True),
        ("no retrain requested", True),
    ]
    false_alarm = _result(change=None, retrain_runs=1)
    assert [p for p, h, _ in false_alarm.verdicts() if not h] == ["no retrain requested"]


def test_the_page_lists_the_promises_timeline_and_runs_with_their_trigger() -> None:
    page = timeline_markdown(_result(restart={"after": "batch 5", "down_s": 12.0}), "story.png")
    assert (
        "| boundary within 2 days of the change | yes | 2025-07-02 vs 2025-07-01 (+1 d) |" in page
    )
    assert "| 3 | batch landed | a.csv |" in page
    assert (
        "| `01234567` | model_retrain_job | sensor residual_drift_sensor | SUCCESS | 40 |" in page
    )
    assert "stopped (SIGTERM) and started again batch 5; it was down 12 s" in page
    assert "![residual ratio per day](story.png)" in page
    assert timeline_png(_result()).startswith(b"\x89PNG")


def test_the_change_point_library_finds_a_level_shift_in_the_daily_mae() -> None:
    days = [f"2025-07-{i:02d}" for i in range(1, 17)]
    mae = [0.20, 0.22, 0.19, 0.21, 0.20, 0.23, 0.45, 0.50, 0.48, 0.52, 0.47, 0.49, 0.5, 0.46]
    daily = [{"date": d, "mae_c": m} for d, m in zip(days, mae, strict=False)]
    assert changepoint_boundary(daily) == "2025-07-07"
    assert changepoint_boundary(daily[:3]) is None  # fewer than two segments of two days


def test_a_second_story_on_the_same_folder_is_refused_in_one_line(tmp_path, capsys) -> None:
    import fcntl

    from pipeline.cli import main

    state = tmp_path / "story"
    state.mkdir()
    (state / "kept.txt").write_text("the first story's")
    with open(tmp_path / ".story.lock", "w") as held:  # the first story holds it
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(["story", "drift", "--state", str(state)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"thermopilot story: error: --state {state}: another story is running there "
        f"(lock {tmp_path / '.story.lock'})"
    ]
    assert (state / "kept.txt").exists()  # nothing emptied


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--days-after", "0"], "--days-after must be 1 to 60, got 0"),
        (["--restart-after", "30"], "--restart-after must be 1 to --days-after (23), got 30"),
        (["--interval", "2"], "--interval must be 5 to 600 seconds, got 2"),
    ],
)
def test_bad_story_flags_are_one_line(tmp_path, capsys, flags, message) -> None:
    from pipeline.cli import main

    assert main(["story", "drift", "--state", str(tmp_path / "s"), *flags]) == 2
    assert capsys.readouterr().err.strip() == f"thermopilot story: error: {message}"
    assert not (tmp_path / "s").exists()

"""Render the office model (building/office.idf, a string.Template) for one run."""

from __future__ import annotations

import datetime as dt
from importlib import resources
from string import Template
from zoneinfo import ZoneInfo

MODEL_PACKAGE = "pipeline.virtual_site.building"
MODEL_FILE = "office.idf"

# US rule since 2007; EnergyPlus reads these phrases directly
_US_DST = "RunPeriodControl:DaylightSavingTime, 2nd Sunday in March, 1st Sunday in November;"


def observes_dst(timezone: str, year: int) -> bool:
    tz = ZoneInfo(timezone)
    return dt.datetime(year, 7, 1, tzinfo=tz).dst() != dt.timedelta(0)


def render_idf(
    start: dt.date,
    days: int,
    timezone: str,
    warmup_days: tuple[int, int] = (1, 3),
) -> str:
    """The model text for a run of `days` whole days from `start` (local clock, with DST
    where the time zone has it, so schedules follow the wall clock like a real office)."""
    if days < 1:
        raise ValueError(f"days must be >= 1, got {days}")
    end = start + dt.timedelta(days=days - 1)
    text = resources.files(MODEL_PACKAGE).joinpath(MODEL_FILE).read_text(encoding="utf-8")
    return Template(text).substitute(
        begin_month=start.month,
        begin_day=start.day,
        begin_year=start.year,
        end_month=end.month,
        end_day=end.day,
        end_year=end.year,
        warmup_min=warmup_days[0],
        warmup_max=warmup_days[1],
        daylight_saving=_US_DST if observes_dst(timezone, start.year) else "",
    )

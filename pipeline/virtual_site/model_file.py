"""Render the office model (building/office.idf, a string.Template) for one run."""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass
from importlib import resources
from string import Template
from zoneinfo import ZoneInfo

MODEL_PACKAGE = "pipeline.virtual_site.building"
MODEL_FILE = "office.idf"

# US rule since 2007; EnergyPlus reads these phrases directly
_US_DST = "RunPeriodControl:DaylightSavingTime, 2nd Sunday in March, 1st Sunday in November;"

# the reference office of building/README.md: 10 m x 8 m x 3 m
_REF_WIDTH_M, _REF_DEPTH_M, _REF_AREA_M2 = 10.0, 8.0, 80.0
_CEILING_M = 3.0


@dataclass(frozen=True)
class Building:
    """The office's size, orientation and design internal gains. The defaults are the
    reference office (80 m2, 5 people); another floor area scales the plan in both directions
    (same 10:8 aspect, same window-to-wall ratio, same height), and the internal mass with it.

    People, their plug loads and the heat lamps are set from Python every step
    (`gains.GainsConfig`); the design values here only size the EnergyPlus objects."""

    floor_area_m2: float = _REF_AREA_M2
    north_axis_deg: float = 0.0
    lights_w_m2: float = 7.0
    base_plug_w_m2: float = 3.0
    max_people: int = 5
    plug_w_per_person: float = 100.0
    heat_lamp_w: float = 400.0

    def __post_init__(self) -> None:
        if not 10.0 <= self.floor_area_m2 <= 5000.0:
            raise ValueError(f"floor_area_m2 must be within 10..5000, got {self.floor_area_m2}")
        if self.max_people < 0 or self.lights_w_m2 < 0 or self.base_plug_w_m2 < 0:
            raise ValueError("people and gains must not be negative")

    @property
    def scale(self) -> float:
        """Linear scale of the plan against the reference office."""
        return math.sqrt(self.floor_area_m2 / _REF_AREA_M2)

    @property
    def width_m(self) -> float:
        return _REF_WIDTH_M * self.scale

    @property
    def depth_m(self) -> float:
        return _REF_DEPTH_M * self.scale

    @property
    def volume_m3(self) -> float:
        return self.floor_area_m2 * _CEILING_M


def _num(value: float) -> str:
    """Shortest text of a number to mm / 0.001 precision: 10.0 -> '10', 2.25 -> '2.25'."""
    return f"{round(value, 3):g}"


def _dec(value: float) -> str:
    """A number with at least one decimal: 7 -> '7.0', 8.25 -> '8.25'."""
    text = f"{round(value, 3):g}"
    return text if "." in text or "e" in text else text + ".0"


def _building_fields(b: Building) -> dict[str, str]:
    s = b.scale
    return {
        "north_axis": _num(b.north_axis_deg),
        "volume": _num(b.volume_m3),
        "floor_area": _num(b.floor_area_m2),
        "w": _num(b.width_m),
        "d": _num(b.depth_m),
        # windows: 1 m from the corners on the south side, centred elsewhere (reference office)
        "sw_a": _num(1.0 * s),
        "sw_b": _num(9.0 * s),
        "ww_a": _num(6.0 * s),
        "ww_b": _num(2.0 * s),
        "nw_a": _num(7.0 * s),
        "nw_b": _num(3.0 * s),
        "furniture_m2": _num(60.0 * b.floor_area_m2 / _REF_AREA_M2),
        "partition_m2": _num(40.0 * b.floor_area_m2 / _REF_AREA_M2),
        "max_people": str(int(b.max_people)),
        "lights_w_m2": _dec(b.lights_w_m2),
        "base_plug_w_m2": _dec(b.base_plug_w_m2),
        "occupant_plug_w": _num(b.max_people * b.plug_w_per_person),
        "heat_lamp_w": _num(b.heat_lamp_w),
    }


def observes_dst(timezone: str, year: int) -> bool:
    tz = ZoneInfo(timezone)
    return dt.datetime(year, 7, 1, tzinfo=tz).dst() != dt.timedelta(0)


def render_idf(
    start: dt.date,
    days: int,
    timezone: str,
    warmup_days: tuple[int, int] = (1, 3),
    building: Building | None = None,
) -> str:
    """The model text for a run of `days` whole days from `start` (local clock, with DST
    where the time zone has it, so schedules follow the wall clock like a real office).
    `building` None is the reference office (the text is the same as Building())."""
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
        **_building_fields(building or Building()),
    )

"""Site files: the TOML that maps a building's BMS points to ThermoPilot roles.

The keys shown in DESIGN.md (`[site]`, `[trends]`, `[points]`, `[[regimes]]`) are a contract;
`[comfort]`, `[actuators]`, `[model]` and `[cleaning]` are optional additions with the
paper's Table 2 values as defaults. Every validation error names the file and the key.
"""

from __future__ import annotations

import datetime as dt
import tomllib
from pathlib import Path
from typing import Any, Literal
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from pipeline.constants import TRV_LEVELS_KW
from pipeline.site.units import ROLE_QUANTITY, UNIT_QUANTITY, default_range

REQUIRED_ROLES = ("zone_temp", "outdoor_temp", "solar", "occupancy")
# The HVAC load is either logged directly or derived from the air side (DESIGN.md).
AIR_SIDE_ROLES = ("supply_airflow", "supply_temp")


class SiteFileError(ValueError):
    """A site file that cannot be used; the message names the file and the key."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SiteInfo(_Strict):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    timezone: str

    @field_validator("timezone")
    @classmethod
    def _known_zone(cls, v: str) -> str:
        try:
            ZoneInfo(v)
        except (ZoneInfoNotFoundError, ValueError) as e:
            raise ValueError(
                f"unknown time zone {v!r} (expected an IANA name such as 'America/New_York')"
            ) from e
        return v


class TrendsFormat(_Strict):
    shape: Literal["wide", "long"] = "wide"
    time_column: str = "timestamp"
    time_format: str | None = None  # strftime format; inferred when absent
    point_column: str = "point"  # long shape only
    value_column: str = "value"  # long shape only
    delimiter: str | None = None  # sniffed when absent
    # the same instant and point read with different values (within a file or across files):
    # "quarantine" keeps neither (both sources named), "newest_file" keeps the reading of the
    # most recently modified file and quarantines the others as `superseded`
    on_conflict: Literal["quarantine", "newest_file"] = "quarantine"
    # readings before this instant (UTC) are clock errors: quarantined as timestamp_implausible
    min_timestamp: dt.date | dt.datetime = dt.date(2000, 1, 1)

    @property
    def min_timestamp_utc(self) -> dt.datetime:
        t = self.min_timestamp
        t = t if isinstance(t, dt.datetime) else dt.datetime(t.year, t.month, t.day)
        return t.replace(tzinfo=dt.UTC) if t.tzinfo is None else t.astimezone(dt.UTC)


class PointSpec(_Strict):
    column: str = Field(min_length=1)
    unit: str
    # analog points are time-weighted means over 15 minutes; "cov" points (counts,
    # states) hold their last value (sample-and-hold).
    kind: Literal["analog", "cov"] | None = None
    min: float | None = None  # plausible range in SI units; role defaults otherwise
    max: float | None = None

    @field_validator("unit")
    @classmethod
    def _known_unit(cls, v: str) -> str:
        if v not in UNIT_QUANTITY:
            raise ValueError(
                f"unknown unit {v!r} (expected one of {', '.join(sorted(UNIT_QUANTITY))})"
            )
        return v


class Regime(_Strict):
    name: str = Field(min_length=1)
    start: dt.date | dt.datetime

    @property
    def start_date(self) -> dt.datetime:
        s = self.start
        return s if isinstance(s, dt.datetime) else dt.datetime(s.year, s.month, s.day)


class Comfort(_Strict):
    occupied_start_hour: float = 6.0
    occupied_end_hour: float = 18.0
    occupied_low_c: float = 21.7
    occupied_high_c: float = 24.0
    unoccupied_low_c: float = 18.3
    unoccupied_high_c: float = 26.7


class Actuators(_Strict):
    supply_airflow_min_occupied_m3s: float = 0.09
    supply_airflow_max_m3s: float = 0.28
    supply_temp_min_c: float = 12.8
    supply_temp_max_c: float = 32.2
    min_outdoor_airflow_m3s: float = 0.03


class ModelSettings(_Strict):
    mae_threshold_c: float = 0.5  # gate of the consistency report
    load_levels_kw: tuple[float, ...] = TRV_LEVELS_KW  # TRV sweep
    # `[model.fit]`: model settings (fields of pipeline/modnn/config.py's ModelConfig) for this
    # site's `thermopilot fit`, e.g. `fb_slope_max = 10.0`; the CLI checks names and types.
    # Empty: the defaults. The variant, seed and threads are the CLI's flags.
    fit: dict[str, bool | int | float] = {}


class Cleaning(_Strict):
    max_fill_minutes: int = Field(default=60, ge=0)  # gaps up to this long are filled and flagged
    # how long a sample stays true when no newer one arrives (change-of-value logging):
    max_hold_minutes: int = Field(default=60, gt=0)  # analog points
    max_hold_minutes_cov: int = Field(default=24 * 60, gt=0)  # counts and states
    min_coverage: float = 0.9  # asset check: share of non-gap steps per point


class StudySettings(_Strict):
    """Grid of the prior-value study; the default is small so the demo stays fast."""

    train_days: tuple[int, ...] = (7, 14)
    val_days: int = 7
    test_days: int = 15
    seeds: int = 1
    variants: tuple[str, ...] = ()  # empty: all five (modnn/config.py VARIANTS)
    epochs: int | None = 40  # cap per run; None: early stopping only
    workers: int = 2


class ControlSettings(_Strict):
    """The controller's comfort rule: the agent may violate at most this much (degC*h/day) on
    the held-out days, or the baseline's violation where that is higher."""

    max_violation_ch_per_day: float = Field(default=0.10, ge=0)


class DeploySettings(_Strict):
    """The registry gate's closed-loop bar: the controller becomes `production` only with at
    least this coil-energy saving against the baseline (and the comfort rule met)."""

    min_saving: float = 0.0


class DriftSettings(_Strict):
    """The drift sensor: retrain when the production model's daily one-day-ahead MAE stays
    above `threshold_ratio` x its validation MAE for `days` days, once the new regime holds
    `min_regime_days` of clean data."""

    threshold_ratio: float = Field(default=2.0, gt=1.0)
    days: int = Field(default=3, ge=1)
    min_regime_days: int = Field(default=14, ge=3)


class SiteConfig(_Strict):
    site: SiteInfo
    trends: TrendsFormat = TrendsFormat()
    points: dict[str, PointSpec]
    regimes: list[Regime] = []
    comfort: Comfort = Comfort()
    actuators: Actuators = Actuators()
    model: ModelSettings = ModelSettings()
    cleaning: Cleaning = Cleaning()
    study: StudySettings = StudySettings()
    control: ControlSettings = ControlSettings()
    deploy: DeploySettings = DeploySettings()
    drift: DriftSettings = DriftSettings()
    source_path: str | None = Field(default=None, exclude=True)

    @model_validator(mode="after")
    def _roles_complete(self) -> SiteConfig:
        for role, spec in self.points.items():
            if role not in ROLE_QUANTITY:
                raise ValueError(
                    f"points.{role}: unknown role (expected one of {', '.join(ROLE_QUANTITY)})"
                )
            want, got = ROLE_QUANTITY[role], UNIT_QUANTITY[spec.unit]
            if want != got:
                raise ValueError(
                    f"points.{role}.unit: {spec.unit!r} is a {got} unit, but {role} is a {want}"
                )
        self._one_role_per_column()
        missing = [r for r in REQUIRED_ROLES if r not in self.points]
        if missing:
            raise ValueError(f"points: missing role(s) {', '.join(missing)}")
        if "hvac_load" not in self.points and not all(r in self.points for r in AIR_SIDE_ROLES):
            raise ValueError(
                "points: missing role hvac_load (or supply_airflow and supply_temp to derive it)"
            )
        starts = [r.start_date for r in self.regimes]
        if starts != sorted(starts):
            raise ValueError("regimes: must be listed in order of start")
        return self

    def _one_role_per_column(self) -> None:
        """A column read as two roles would silently lose one of them: refuse it."""
        seen: dict[str, str] = {}
        for role, spec in self.points.items():
            if spec.column in seen:
                raise ValueError(
                    f"points.{seen[spec.column]}.column and points.{role}.column are both "
                    f"{spec.column!r} (a column plays one role)"
                )
            seen[spec.column] = role

    def derivation_spec(self) -> dict[str, Any]:
        """What the stored samples are derived with: the reading of a file depends on these keys
        (time zone, [trends], [points]) and on nothing else of the site file."""
        return {
            "site.timezone": self.site.timezone,
            "trends": self.trends.model_dump(mode="json"),
            "points": {r: p.model_dump(mode="json") for r, p in sorted(self.points.items())},
        }

    @property
    def tz(self) -> ZoneInfo:
        return ZoneInfo(self.site.timezone)

    def plausible_range(self, role: str) -> tuple[float, float]:
        """Range of believable SI values of a role: the point's min/max, else the role's default."""
        lo, hi = default_range(role)
        spec = self.points[role]
        return (spec.min if spec.min is not None else lo, spec.max if spec.max is not None else hi)

    def column_to_role(self) -> dict[str, str]:
        return {spec.column: role for role, spec in self.points.items()}


def _loc(err: Any) -> str:
    return ".".join(str(p) for p in err["loc"]) or "(top level)"


def load_site(path: str | Path) -> SiteConfig:
    """Read and validate a site file; raise SiteFileError naming the file and key on any problem."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise SiteFileError(f"{path}: site file not found") from e
    except tomllib.TOMLDecodeError as e:
        raise SiteFileError(f"{path}: not valid TOML: {e}") from e
    try:
        cfg = SiteConfig.model_validate(raw)
    except ValidationError as e:
        first = e.errors()[0]
        msg = first["msg"].removeprefix("Value error, ")
        extra = f" (and {e.error_count() - 1} more problem(s))" if e.error_count() > 1 else ""
        raise SiteFileError(f"{path}: {_loc(first)}: {msg}{extra}") from e
    return cfg.model_copy(update={"source_path": str(path)})

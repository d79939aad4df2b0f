"""Site files: the TOML that maps a building's BMS points to ThermoPilot roles.

The keys shown in DESIGN.md (`[site]`, `[trends]`, `[points]`, `[[regimes]]`) are a contract;
`[comfort]`, `[actuators]`, `[model]` and `[cleaning]` are optional additions with the
paper's Table 2 values as defaults. Every validation error names the file and the key.
"""

from __future__ import annotations

import datetime as dt
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from pipeline.constants import TRV_LEVELS_KW
from pipeline.site.units import ROLE_QUANTITY, UNIT_QUANTITY, default_range

REQUIRED_ROLES = ("zone_temp", "outdoor_temp", "solar", "occupancy")
# The HVAC load is either logged directly or derived from the air side (DESIGN.md).
AIR_SIDE_ROLES = ("supply_airflow", "supply_temp")


class SiteFileError(ValueError):
    """A site file that cannot be used; the message names the file and the key."""


class _Strict(BaseModel):
    # a field's docstring is its description: the site-file reference (docs/) is generated
    # from these models, so it cannot drift from the code
    # no key of a site file is infinite or NaN: a bound of inf or a gain of nan is a typo
    model_config = ConfigDict(
        extra="forbid", frozen=True, use_attribute_docstrings=True, allow_inf_nan=False
    )


class SiteInfo(_Strict):
    """The building: its name (the Dagster partition, the registry's model names) and clock."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    """letters, digits, `_`, `.` and `-`; names the partition, the warehouse and the models"""
    timezone: str
    """the IANA time zone of the BMS's local clock, e.g. `America/New_York`"""

    @field_validator("timezone")
    @classmethod
    def _known_zone(cls, v: str) -> str:
        try:
            ZoneInfo(v)
        except (ZoneInfoNotFoundError, ValueError, OSError) as e:  # "America": a folder
            raise ValueError(
                f"unknown time zone {v!r} (expected an IANA name such as 'America/New_York')"
            ) from e
        return v


class TrendsFormat(_Strict):
    """How the BMS exports look."""

    shape: Literal["wide", "long"] = "wide"
    """`wide`: one column per point; `long`: one row per (time, point, value)"""
    time_column: str = "timestamp"
    """the column holding each row's local time"""
    time_format: str | None = None
    """a strftime format of the time column; inferred when absent"""
    point_column: str = "point"
    """long shape only: the column naming the point"""
    value_column: str = "value"
    """long shape only: the column holding the reading"""
    delimiter: str | None = None
    """the field separator; sniffed when absent"""
    on_conflict: Literal["quarantine", "newest_file"] = "quarantine"
    """the same instant and point read with different values (within a file or across files):
    `quarantine` keeps neither (both sources named), `newest_file` keeps the reading of the
    most recently modified file and quarantines the others as `superseded`"""
    min_timestamp: dt.date | dt.datetime = dt.date(2000, 1, 1)
    """readings before this instant (UTC) are clock errors: quarantined as
    `timestamp_implausible`"""
    max_file_mb: float = Field(default=4096.0, gt=0, le=1 << 20, allow_inf_nan=False)
    """the largest export one ingest reads [MiB]; a larger file or stream is refused with one
    line (`/dev/zero` given by mistake must not fill the disk)"""

    @property
    def min_timestamp_utc(self) -> dt.datetime:
        t = self.min_timestamp
        t = t if isinstance(t, dt.datetime) else dt.datetime(t.year, t.month, t.day)
        return t.replace(tzinfo=dt.UTC) if t.tzinfo is None else t.astimezone(dt.UTC)


def _known_unit(v: str) -> str:
    if v not in UNIT_QUANTITY:
        raise ValueError(f"unknown unit {v!r} (expected one of {', '.join(sorted(UNIT_QUANTITY))})")
    return v


class PointSpec(_Strict):
    """One role's point in the exports (`[points.ROLE]`, or `ROLE = { column = ..., unit = ... }`)."""

    column: str = Field(min_length=1)
    """the column (wide) or point name (long) in the export"""
    unit: str
    """the point's unit as exported; converted to SI on ingest"""
    kind: Literal["analog", "cov"] | None = None
    """`analog` points are time-weighted means over 15 minutes; `cov` points (counts, states)
    hold their last value (sample-and-hold); the role's default when absent"""
    min: float | None = None
    """lower end of the plausible range in SI units (the role's default otherwise)"""
    max: float | None = None
    """upper end of the plausible range in SI units (the role's default otherwise)"""

    @field_validator("unit")
    @classmethod
    def _known_unit(cls, v: str) -> str:
        return _known_unit(v)


class Regime(_Strict):
    """A known change of how the building is used (`[[regimes]]`): training windows never cross
    one, and a model is trained on one regime."""

    name: str = Field(min_length=1)
    """the regime's name, as the clean table's `regime` column shows it"""
    start: dt.date | dt.datetime
    """its first local day (or local date-time, without an offset: the site's clock)"""

    @field_validator("start")
    @classmethod
    def _local(cls, v: dt.date | dt.datetime) -> dt.date | dt.datetime:
        if isinstance(v, dt.datetime) and v.tzinfo is not None:
            raise ValueError(
                f"{v.isoformat()} has an offset: a regime starts on the site's local clock "
                "(give a date, or a date-time without an offset)"
            )
        return v

    @property
    def start_date(self) -> dt.datetime:
        s = self.start
        return s if isinstance(s, dt.datetime) else dt.datetime(s.year, s.month, s.day)


class Comfort(_Strict):
    """The comfort bounds by local time (the paper's Table 2)."""

    occupied_start_hour: float = Field(default=6.0, ge=0, le=24)
    """local hour the occupied band starts"""
    occupied_end_hour: float = Field(default=18.0, ge=0, le=24)
    """local hour the occupied band ends"""
    occupied_low_c: float = Field(default=21.7, ge=-20, le=50)
    """lower bound while occupied [°C]"""
    occupied_high_c: float = Field(default=24.0, ge=-20, le=50)
    """upper bound while occupied [°C]"""
    unoccupied_low_c: float = Field(default=18.3, ge=-20, le=50)
    """lower bound while unoccupied [°C]"""
    unoccupied_high_c: float = Field(default=26.7, ge=-20, le=50)
    """upper bound while unoccupied [°C]"""

    @model_validator(mode="after")
    def _ordered(self) -> Comfort:
        if self.occupied_start_hour >= self.occupied_end_hour:
            raise ValueError("occupied_start_hour must be before occupied_end_hour")
        if self.occupied_low_c >= self.occupied_high_c:
            raise ValueError("occupied_low_c must be below occupied_high_c")
        if self.unoccupied_low_c >= self.unoccupied_high_c:
            raise ValueError("unoccupied_low_c must be below unoccupied_high_c")
        return self


class Actuators(_Strict):
    """The AHU's equipment bounds (the paper's Table 2): every controller's output is clipped
    to them."""

    supply_airflow_min_occupied_m3s: float = Field(default=0.09, ge=0, le=1000)
    """the least supply airflow while occupied [m³/s]"""
    supply_airflow_max_m3s: float = Field(default=0.28, gt=0, le=1000)
    """the most supply airflow [m³/s]; also the fan's design airflow"""
    supply_temp_min_c: float = Field(default=12.8, ge=-20, le=80)
    """the lowest supply-air temperature [°C]"""
    supply_temp_max_c: float = Field(default=32.2, ge=-20, le=80)
    """the highest supply-air temperature [°C]"""
    min_outdoor_airflow_m3s: float = Field(default=0.03, ge=0, le=1000)
    """the minimum outdoor air while occupied [m³/s]"""

    @model_validator(mode="after")
    def _ordered(self) -> Actuators:
        if self.supply_airflow_min_occupied_m3s > self.supply_airflow_max_m3s:
            raise ValueError(
                "supply_airflow_min_occupied_m3s must not exceed supply_airflow_max_m3s"
            )
        if self.min_outdoor_airflow_m3s > self.supply_airflow_max_m3s:
            raise ValueError("min_outdoor_airflow_m3s must not exceed supply_airflow_max_m3s")
        if self.supply_temp_min_c >= self.supply_temp_max_c:
            raise ValueError("supply_temp_min_c must be below supply_temp_max_c")
        return self


class PlantSettings(_Strict):
    """The plant's electricity (`[plant]`): what the KPIs of record, the reward and the gate
    count. Electric power = heating load / COP + cooling load / COP + fan power, and the fan's
    power goes with the cube of airflow from its design point."""

    cop_heating: float = Field(default=3.0, gt=0, allow_inf_nan=False)
    """heat delivered per unit of electricity by the heating coil (a heat pump: 3)"""
    cop_cooling: float = Field(default=3.0, gt=0, allow_inf_nan=False)
    """heat removed per unit of electricity by the cooling coil and its chiller"""
    fan_design_w: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    """fan power at the design airflow [W]; absent: 250 W per 0.28 m³/s of design airflow
    (~500 Pa at 60 % efficiency, the reference office's fan)"""
    fan_design_m3s: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    """the fan's design airflow [m³/s]; absent: `[actuators] supply_airflow_max_m3s`"""


class TariffSettings(_Strict):
    """What the electricity costs and emits (`[tariff]`): an energy price by hour, weekday and
    season, a demand charge on each month's peak, and a CO₂ factor. The defaults are a
    typical US commercial time-of-use rate, stated so the cost figures can be read."""

    energy_price_per_kwh: float = Field(default=0.12, ge=0, allow_inf_nan=False)
    """the off-peak energy price [currency/kWh]"""
    peak_price_per_kwh: float = Field(default=0.20, ge=0, allow_inf_nan=False)
    """the on-peak energy price [currency/kWh]"""
    peak_start_hour: float = Field(default=12.0, ge=0, le=24)
    """local hour the peak window starts"""
    peak_end_hour: float = Field(default=18.0, ge=0, le=24)
    """local hour the peak window ends"""
    peak_weekdays_only: bool = True
    """the peak window applies Monday to Friday only"""
    peak_months: tuple[int, ...] = (6, 7, 8, 9)
    """the months with a peak window (the summer season); other months are off-peak"""
    demand_charge_per_kw: float = Field(default=15.0, ge=0, allow_inf_nan=False)
    """charge per kW of each calendar month's highest 15-minute electric demand"""
    co2_kg_per_kwh: float = Field(default=0.4, ge=0, allow_inf_nan=False)
    """emissions per kWh of electricity [kg CO₂/kWh]"""
    currency: str = "USD"
    """the currency of the prices (a label)"""


class ModelTuning(_Strict):
    """`[model.tune]`: the budget of the `pimodnn_tuning` asset's Optuna study (settings chosen
    on the validation span; `pipeline/study/tuning.py`). The study re-runs only when the rows
    it reads change (a new regime, corrected data), so a weekly retrain re-uses it."""

    trials: int = Field(default=24, ge=0, le=10_000)
    """trials to finish (completed or pruned); 0: no tuning, the defaults and [model.fit]"""
    timeout_s: float | None = Field(default=900.0, gt=0)
    """stop starting trials after this many seconds (the trial count then varies with speed)"""
    workers: int = Field(default=1, ge=1, le=64)
    """processes sharing the study; 1 keeps the study reproducible on one machine"""
    seed: int = Field(default=0, ge=0, le=2**32 - 1)
    """the TPE sampler's seed"""
    finalists: int = Field(default=4, ge=0, le=100)
    """the best trials (and the base settings) fitted again on seeds 1 and 2, the mean over
    three seeds choosing (one seed's luck otherwise picks the winner); 0 or 1: the best trial
    alone"""


class ModelSettings(_Strict):
    """The zone model and its consistency gate."""

    mae_threshold_c: float = 0.5
    """the consistency gate's bar on the rolling test MAE [°C]"""
    load_levels_kw: tuple[float, ...] = TRV_LEVELS_KW
    """the HVAC load levels of the temperature-response-violation sweep [kW]"""
    # inf and nan pass here so that ModelConfig's own check names the setting and its range
    fit: dict[str, bool | int | Annotated[float, AllowInfNan(True)]] = {}
    """`[model.fit]`: model settings (fields of `pipeline/modnn/config.py`'s ModelConfig) for
    this site's fits, e.g. `fb_slope_max = 10.0`; names and types are checked. Empty: the
    defaults. The variant, seed and threads are the CLI's flags."""

    @field_validator("fit")
    @classmethod
    def _fit_checked(cls, v: dict[str, Any]) -> dict[str, Any]:
        """Names, types and the stated ranges (ModelConfig's BOUNDS), checked when the site file
        is read, so every command refuses a bad `[model.fit]` and not only `fit`."""
        from pipeline.modnn.config import site_fit_changes

        site_fit_changes(v)  # its messages name the key (model.fit.KEY), as load_site shows
        return v

    tune: ModelTuning = ModelTuning()
    """`[model.tune]`: how much the pipeline may spend choosing the model's settings"""


class Cleaning(_Strict):
    """How raw samples become the clean 15-minute table."""

    max_fill_minutes: int = Field(default=60, ge=0)
    """gaps up to this long are filled and flagged; longer ones stay gaps"""
    max_hold_minutes: int = Field(default=60, gt=0)
    """how long an analog sample stays true when no newer one arrives (change-of-value
    logging)"""
    max_hold_minutes_cov: int = Field(default=24 * 60, gt=0)
    """the same for counts and states"""
    min_coverage: float = 0.9
    """asset check: the least share of non-gap steps per point"""


class StudySettings(_Strict):
    """Grid of the prior-value study; the default is small so the demo stays fast."""

    train_days: tuple[int, ...] = (7, 14)
    """training sizes of the grid [days]"""
    val_days: int = 7
    """validation span [days]"""
    test_days: int = 15
    """test span, the same for every run [days]"""
    seeds: int = 1
    """seeds per cell"""
    variants: tuple[str, ...] = ()
    """model variants; empty: all five (`pipeline/modnn/config.py` VARIANTS)"""
    epochs: int | None = 40
    """epoch cap per run; absent: early stopping only"""
    workers: int = 2
    """processes training at once"""


class ControlSettings(_Strict):
    """The controller's comfort rule: the agent may violate at most this much (degC*h/day) on
    the held-out days, or the baseline's violation where that is higher."""

    max_violation_ch_per_day: float = Field(default=0.10, ge=0)
    """the agent's comfort bar on the held-out days [°C·h/day] (the baseline's, if higher)"""
    comfort_guard_k: float = Field(default=0.0, ge=0, le=2.0, allow_inf_nan=False)
    """the comfort guard's band [K]: within this much of a comfort bound in force, the zone
    gets at least the conditioning of the rules the agent was pulled towards (0, the default:
    off). It runs in the closed-loop evaluation and in the bundle alike
    (`hvac/comfort_guard.py`). Choose it on the site's own train and validation days
    (`benchmarks/choose_comfort_guard.py`): it chose 0.4 for the virtual office, and on the
    fleet's Tampa building it raised the violation, so it is off unless a site sets it"""
    teacher_trial_share: float = Field(default=0.5, ge=0, le=1.0, allow_inf_nan=False)
    """the teacher's comfort trial (`control/site_trial.py`): the settings the model ranks
    best are tried on the virtual site over the validation days, and a teacher may show
    there at most this share of `max_violation_ch_per_day` (0: no trial, the model's choice
    stands). Chosen on the fleet's train days (`benchmarks/choose_teacher_trial.py`)"""


class DeploySettings(_Strict):
    """The registry gate's closed-loop bar: the controller becomes `production` only with at
    least this electric saving against the baseline of record, Guideline 36 with its
    economizer (and the comfort rule met)."""

    min_saving: float = Field(default=0.05, allow_inf_nan=False)
    """the least electric saving against Guideline 36 with its economizer for `production`
    (a fraction: 0.05 is 5 %)"""


class DriftSettings(_Strict):
    """The drift sensor: retrain when the production model's daily one-day-ahead MAE stays
    above `threshold_ratio` x its validation MAE for `days` days, once the new regime holds
    `min_regime_days` of clean data."""

    threshold_ratio: float = Field(default=2.0, gt=1.0)
    """daily MAE over validation MAE above which a day counts as drifted"""
    days: int = Field(default=3, ge=1)
    """drifted days in a row before a boundary is suggested"""
    min_regime_days: int = Field(default=14, ge=3)
    """clean days of the new regime needed before a retrain is requested"""
    retrain: Literal["controller", "model"] = "controller"
    """what a drift retrain runs: "controller", the model and the whole controller chain after
    it (`retrain_job`); "model", the zone model alone (`model_retrain_job`: tuning, fit,
    consistency report, residuals)"""


_OBJECT_ID = r"^[a-z][a-z-]*,[0-9]{1,7}$"
BACNET_READ_ROLES = ("zone_temp", "outdoor_temp", "solar", "occupancy")
BACNET_COMMAND_ROLES = ("supply_airflow", "outdoor_airflow", "supply_temp")


class BacnetPoint(_Strict):
    """One point the controller reads (`[bacnet.points.ROLE]`)."""

    object: str = Field(pattern=_OBJECT_ID)
    """the BACnet object, `type,instance` as BACnet names it, e.g. `analog-input,1`"""
    property: str = Field(default="present-value", pattern=r"^[a-z][a-z-]*$")
    """the property read"""
    unit: str
    """the unit the device reports the value in; checked against the object's `units`
    property when `thermopilot serve` starts"""

    @field_validator("unit")
    @classmethod
    def _known_unit(cls, v: str) -> str:
        return _known_unit(v)


class BacnetCommand(_Strict):
    """One command the controller writes (`[bacnet.commands.ROLE]`): a commandable object
    whose priority array the BMS's own sequence also writes, at a lower priority."""

    object: str = Field(pattern=_OBJECT_ID)
    """the commandable BACnet object, e.g. `analog-value,1`"""
    unit: str
    """the unit the object takes"""
    priority: int = Field(default=13, ge=1, le=16)
    """the priority-array slot written (13, the default, sits above a BMS programme's 16 and
    below life safety and manual operator overrides, 1-8); relinquishing writes NULL there"""

    @field_validator("unit")
    @classmethod
    def _known_unit(cls, v: str) -> str:
        return _known_unit(v)


class BacnetSettings(_Strict):
    """`thermopilot serve` on the wire (`[bacnet]`): the BMS device, the points the bundle
    reads, the three commands it writes, a heartbeat and the watchdog's limits. Absent: the
    site is not served over BACnet."""

    device_address: str = Field(pattern=r"^[0-9]{1,3}(\.[0-9]{1,3}){3}(:[0-9]{1,5})?$")
    """the device's BACnet/IP address, `host:port` (port 47808 when absent)"""
    device_instance: int = Field(ge=0, le=4_194_302)
    """the device object's instance number"""
    local_address: str = Field(
        default="127.0.0.1", pattern=r"^[0-9]{1,3}(\.[0-9]{1,3}){3}(:[0-9]{1,5})?$"
    )
    """the controller's own address; without a port, a free one is chosen"""
    points: dict[str, BacnetPoint]
    """`[bacnet.points]`: role -> point, every role the bundle reads (zone_temp,
    outdoor_temp, solar, occupancy)"""
    commands: dict[str, BacnetCommand]
    """`[bacnet.commands]`: supply_airflow, outdoor_airflow and supply_temp"""
    heartbeat: str = Field(pattern=_OBJECT_ID)
    """a writable object the controller counts up every step; the BMS's watchdog releases the
    supervisory priority when it stops moving"""
    timeout_s: float = Field(default=2.0, gt=0, le=60)
    """how long one read or write may take before it counts as failed [s]"""
    poll_s: float = Field(default=1.0, gt=0, le=900)
    """how often the device's clock is read to find the next 15-minute step [s]; a poll that
    fails counts as a failed read"""
    failed_reads: int = Field(default=3, ge=1, le=1000)
    """failed reads in a row after which every command is relinquished"""
    fallback_minutes: float = Field(default=60.0, ge=0, le=1440)
    """the shield's fallback may decide this long (device time) before every command is
    relinquished, so the BMS's own sequence runs instead of the bundle's copy of it"""

    @model_validator(mode="after")
    def _complete(self) -> BacnetSettings:
        for role in self.points:
            if role not in BACNET_READ_ROLES:
                raise ValueError(
                    f"points.{role}: not a role the bundle reads "
                    f"(expected {', '.join(BACNET_READ_ROLES)})"
                )
        missing = [r for r in BACNET_READ_ROLES if r not in self.points]
        if missing:
            raise ValueError(f"points: missing role(s) {', '.join(missing)}")
        for role in self.commands:
            if role not in BACNET_COMMAND_ROLES:
                raise ValueError(
                    f"commands.{role}: not a command (expected {', '.join(BACNET_COMMAND_ROLES)})"
                )
        missing = [r for r in BACNET_COMMAND_ROLES if r not in self.commands]
        if missing:
            raise ValueError(f"commands: missing command(s) {', '.join(missing)}")
        units = {r: p.unit for r, p in self.points.items()}
        units |= {r: c.unit for r, c in self.commands.items()}
        for role, unit in units.items():
            want, got = ROLE_QUANTITY[role], UNIT_QUANTITY[unit]
            if want != got:
                table = "points" if role in self.points else "commands"
                raise ValueError(
                    f"{table}.{role}.unit: {unit!r} is a {got} unit, but {role} is a {want}"
                )
        objects = [p.object for p in self.points.values()]
        objects += [c.object for c in self.commands.values()] + [self.heartbeat]
        dup = sorted({o for o in objects if objects.count(o) > 1})
        if dup:
            raise ValueError(f"{dup[0]} is mapped twice (an object plays one part)")
        for addr in (self.device_address, self.local_address):
            host, _, port = addr.partition(":")
            if any(int(x) > 255 for x in host.split(".")) or (port and not 0 < int(port) < 65536):
                raise ValueError(f"{addr!r} is not an IPv4 address with an optional port")
        return self


class SiteConfig(_Strict):
    """A site file: one building, one TOML file in `sites/`."""

    site: SiteInfo
    """`[site]`: name and time zone (required)"""
    trends: TrendsFormat = TrendsFormat()
    """`[trends]`: the shape of the exports"""
    points: dict[str, PointSpec]
    """`[points]`: role -> point (required: zone_temp, outdoor_temp, solar, occupancy, and
    hvac_load or supply_airflow with supply_temp)"""
    regimes: list[Regime] = []
    """`[[regimes]]`: declared changes of use, in order of start"""
    comfort: Comfort = Comfort()
    """`[comfort]`: comfort bounds by local time"""
    actuators: Actuators = Actuators()
    """`[actuators]`: the AHU's equipment bounds"""
    plant: PlantSettings = PlantSettings()
    """`[plant]`: COPs and the fan, for electricity"""
    tariff: TariffSettings = TariffSettings()
    """`[tariff]`: energy prices, demand charge and CO₂ factor"""
    model: ModelSettings = ModelSettings()
    """`[model]`: the zone model and its gate"""
    cleaning: Cleaning = Cleaning()
    """`[cleaning]`: gap filling and sample holding"""
    study: StudySettings = StudySettings()
    """`[study]`: the prior-value study's grid"""
    control: ControlSettings = ControlSettings()
    """`[control]`: the agent's comfort rule"""
    deploy: DeploySettings = DeploySettings()
    """`[deploy]`: the registry gate's closed-loop bar"""
    drift: DriftSettings = DriftSettings()
    """`[drift]`: when residuals ask for a retrain"""
    bacnet: BacnetSettings | None = None
    """`[bacnet]`: the BMS device `thermopilot serve` talks to (absent: not served)"""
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


SITE_FILE_LIMIT = 1 << 20  # a site file is a few KB


def load_site(path: str | Path) -> SiteConfig:
    """Read and validate a site file; raise SiteFileError naming the file and key on any problem."""
    path = Path(path)
    if path.is_dir():
        raise SiteFileError(f"{path}: is a directory (expected a site file, TOML)")
    if path.exists() and not path.is_file():
        raise SiteFileError(f"{path}: not a regular file (expected a site file, TOML)")
    try:
        with path.open("rb") as f:
            data = f.read(SITE_FILE_LIMIT + 1)
    except FileNotFoundError as e:
        raise SiteFileError(f"{path}: site file not found") from e
    except OSError as e:
        raise SiteFileError(f"{path}: cannot be read ({e.strerror})") from e
    if len(data) > SITE_FILE_LIMIT:
        raise SiteFileError(f"{path}: more than {SITE_FILE_LIMIT >> 20} MiB: not a site file")
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise SiteFileError(
            f"{path}, line {line}: not UTF-8 text (save the site file as UTF-8)"
        ) from e
    except tomllib.TOMLDecodeError as e:
        raise SiteFileError(f"{path}: not valid TOML: {e}") from e
    try:
        cfg = SiteConfig.model_validate(raw)
    except ValidationError as e:
        first = e.errors()[0]
        msg = first["msg"].removeprefix("Value error, ")
        extra = f" (and {e.error_count() - 1} more problem(s))" if e.error_count() > 1 else ""
        loc = _loc(first)
        where = msg if msg.startswith(loc) else f"{loc}: {msg}"  # a message naming its key
        raise SiteFileError(f"{path}: {where}{extra}") from e
    return cfg.model_copy(update={"source_path": str(path)})

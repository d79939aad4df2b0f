"""A fleet of virtual sites: N different offices (climate, floor area, internal gains, seed).

`fleet_specs(n, seed)` draws the buildings; site i depends only on (seed, i), so the first
two sites of a fleet of three are the fleet of two. `write_fleet(n, days, out_dir)` simulates
each under the baseline with excitation and writes

    out_dir/<site-name>/<prefix>_YYYY-MM.csv   the BMS trend exports (long CSV, naive local time)
    out_dir/sites/<site-name>.toml             its site file (the keys of sites/virtual_office.toml)
    out_dir/fleet.json                         the specs, to rebuild each FleetSite (`load_fleet`)

Climates cycle through the TMY3 files the EnergyPlus wheel ships, in an order that puts
different climates first (dulles, tampa, chicago, san_francisco, golden). Each site's
[site] timezone is its weather station's. Airflow limits and the minimum outdoor air scale
with the floor area (ASHRAE 62.1: 2.5 L/s per person + 0.3 L/s per m2), the maximum supply
airflow also with the design internal-gain density; the comfort bounds are the paper's
Table 2 for every site (they are about people, not floor area).
"""

from __future__ import annotations

import datetime as dt
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.hvac.baseline import ExcitationSettings
from pipeline.site.config import Actuators, Comfort, SiteConfig, load_site
from pipeline.virtual_site.gains import GainsConfig
from pipeline.virtual_site.model_file import Building
from pipeline.virtual_site.trendlog import TrendLogSettings
from pipeline.virtual_site.weather import resolve

FLEET_CLIMATES = ("dulles", "tampa", "chicago", "san_francisco", "golden")
FLEET_AREAS_M2 = (90.0, 200.0, 60.0, 320.0, 140.0)
FLEET_MANIFEST = "fleet.json"
SITES_FOLDER = "sites"
_REF = Building()  # the reference office: 80 m2, 5 people
_REF_ACT = Actuators(min_outdoor_airflow_m3s=0.0365)
_REF_GAIN_W_M2 = (  # design sensible gain density of the reference office, W/m2
    _REF.lights_w_m2 + _REF.base_plug_w_m2 + _REF.max_people * (75.0 + 100.0) / 80.0
)
_LAMP_W_PER_PERSON = 80.0  # the reference office: 400 W of lamps for 5 occupants


@dataclass(frozen=True)
class FleetSite:
    """One virtual building of the fleet: what to simulate and what its site file says."""

    name: str  # [site] name and folder name, e.g. "fleet-02-tampa"
    weather: str  # short name of a shipped TMY3 file
    timezone: str  # IANA zone of the weather station
    building: Building
    seed: int  # gains, excitation and logger seed of the simulation
    attendance: float = 0.85
    regime_change: dt.date | None = None  # heat lamps replace the occupants from this date

    @property
    def area_factor(self) -> float:
        return self.building.floor_area_m2 / _REF.floor_area_m2

    @property
    def gain_density_w_m2(self) -> float:
        b = self.building
        return (
            b.lights_w_m2
            + b.base_plug_w_m2
            + b.max_people * (75.0 + b.plug_w_per_person) / b.floor_area_m2
        )

    def gains_config(self, regime_change: dt.date | None = None) -> GainsConfig:
        """The occupants, plug loads and lamps of this building (for `OfficeGains`)."""
        b = self.building
        return GainsConfig(
            max_people=b.max_people,
            attendance=self.attendance,
            plug_w_per_person=b.plug_w_per_person,
            heat_lamp_w=b.heat_lamp_w,
            regime_change=regime_change if regime_change is not None else self.regime_change,
        )

    def actuators(self) -> Actuators:
        """Limits of the AHU, scaled from the reference office by floor area (and, for the
        maximum supply airflow, by the design gain density where it is higher)."""
        f = self.area_factor
        gain = max(1.0, self.gain_density_w_m2 / _REF_GAIN_W_M2)
        oa = (2.5 * self.building.max_people + 0.3 * self.building.floor_area_m2) / 1000.0
        return Actuators(
            supply_airflow_min_occupied_m3s=round(_REF_ACT.supply_airflow_min_occupied_m3s * f, 4),
            supply_airflow_max_m3s=round(_REF_ACT.supply_airflow_max_m3s * f * gain, 4),
            supply_temp_min_c=_REF_ACT.supply_temp_min_c,
            supply_temp_max_c=_REF_ACT.supply_temp_max_c,
            min_outdoor_airflow_m3s=round(oa, 4),
        )

    def comfort(self) -> Comfort:
        return Comfort()

    def excitation_settings(self) -> ExcitationSettings:
        """The excitation of the reference office, its airflow steps scaled by floor area."""
        ref = ExcitationSettings()
        return replace(
            ref,
            airflow_m3s=round(ref.airflow_m3s * self.area_factor, 4),
            outdoor_airflow_m3s=round(ref.outdoor_airflow_m3s * self.area_factor, 4),
        )

    def trend_settings(self) -> TrendLogSettings:
        return TrendLogSettings(seed=self.seed + 2, file_prefix=self.name.replace("-", "_"))

    def site_toml(self) -> str:
        """The site file: the keys of sites/virtual_office.toml, this building's values."""
        return _site_toml(self)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["regime_change"] = self.regime_change.isoformat() if self.regime_change else None
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FleetSite:
        d = dict(d)
        d["building"] = Building(**d["building"])
        rc = d.get("regime_change")
        d["regime_change"] = dt.date.fromisoformat(rc) if rc else None
        return cls(**d)


def _site_name(i: int, weather: str) -> str:
    return f"fleet-{i + 1:02d}-{weather.replace('_', '-')}"


def fleet_site(
    i: int, seed: int = 0, regime_change: dt.date | None = dt.date(2025, 7, 1)
) -> FleetSite:
    """Site i of the fleet drawn with `seed` (independent of the fleet's size)."""
    if i < 0:
        raise ValueError(f"site index must be >= 0, got {i}")
    rng = np.random.default_rng([seed, i, 13])
    weather = FLEET_CLIMATES[i % len(FLEET_CLIMATES)]
    w = resolve(weather)
    # a ladder of sizes (small office .. a floor of one), jittered: the first five differ widely
    area = float(np.round(FLEET_AREAS_M2[i % len(FLEET_AREAS_M2)] * rng.uniform(0.85, 1.15), 0))
    m2_per_person = float(rng.uniform(10.0, 20.0))
    people = max(1, round(area / m2_per_person))
    building = Building(
        floor_area_m2=area,
        north_axis_deg=float(np.round(rng.uniform(-30.0, 30.0), 0)),
        lights_w_m2=float(np.round(rng.uniform(5.0, 9.0), 1)),
        base_plug_w_m2=float(np.round(rng.uniform(2.0, 5.0), 1)),
        max_people=people,
        plug_w_per_person=float(np.round(rng.uniform(70.0, 130.0), 0)),
        heat_lamp_w=float(np.round(_LAMP_W_PER_PERSON * people, 0)),
    )
    return FleetSite(
        name=_site_name(i, weather),
        weather=w.name,
        timezone=w.timezone,
        building=building,
        seed=int(seed * 1000 + i),
        attendance=float(np.round(rng.uniform(0.75, 0.95), 2)),
        regime_change=regime_change,
    )


def fleet_specs(
    n: int, seed: int = 0, regime_change: dt.date | None = dt.date(2025, 7, 1)
) -> list[FleetSite]:
    """N different virtual buildings; the first min(n, 5) have different climates."""
    if n < 1:
        raise ValueError(f"a fleet has at least one site, got {n}")
    return [fleet_site(i, seed, regime_change) for i in range(n)]


def _f(x: float) -> str:
    return repr(round(float(x), 4))


def _site_toml(s: FleetSite) -> str:
    b, a, c = s.building, s.actuators(), s.comfort()
    flow_max = round(max(0.5, 1.8 * a.supply_airflow_max_m3s), 3)
    occ_max = float(max(20, 4 * b.max_people))
    regimes = (
        f'[[regimes]]\nname = "heat_lamps"\nstart = "{s.regime_change.isoformat()}"\n\n'
        if s.regime_change
        else ""
    )
    return f"""# A virtual site of the fleet (pipeline/virtual_site/fleet.py): the EnergyPlus office
# scaled to {_f(b.floor_area_m2)} m2 (plan {b.width_m:.1f} m x {b.depth_m:.1f} m, rotated {_f(b.north_axis_deg)} deg),
# up to {b.max_people} occupants ({_f(b.plug_w_per_person)} W plug load each), lights {_f(b.lights_w_m2)} W/m2,
# base plug loads {_f(b.base_plug_w_m2)} W/m2, weather {s.weather} TMY3, simulation seed {s.seed}.
# Written by `thermopilot site simulate --fleet N`; the trends are in ../{s.name}/.
[site]
name = "{s.name}"
timezone = "{s.timezone}"

[trends]
shape = "long"                       # columns timestamp, point, value (change-of-value log)
time_column = "timestamp"
time_format = "%Y-%m-%d %H:%M:%S"    # naive local wall clock, daylight-saving jumps included
point_column = "point"
value_column = "value"

[points]
zone_temp       = {{ column = "RM-101.ZN-T",    unit = "degF" }}
outdoor_temp    = {{ column = "WX.OA-T",        unit = "degF",  min = -35.0, max = 50.0 }}
solar           = {{ column = "WX.SOL-RAD",     unit = "W/m2" }}
occupancy       = {{ column = "RM-101.OCC-CNT", unit = "count", min = 0.0, max = {_f(occ_max)} }}
supply_airflow  = {{ column = "AHU-1.SA-CFM",   unit = "cfm",   min = 0.0, max = {_f(flow_max)} }}
outdoor_airflow = {{ column = "AHU-1.OA-CFM",   unit = "cfm",   min = 0.0, max = {_f(flow_max)} }}
supply_temp     = {{ column = "AHU-1.SA-T",     unit = "degF" }}
mixed_temp      = {{ column = "AHU-1.MA-T",     unit = "degF" }}

{regimes}[comfort]   # paper Table 2
occupied_start_hour = {_f(c.occupied_start_hour)}
occupied_end_hour = {_f(c.occupied_end_hour)}
occupied_low_c = {_f(c.occupied_low_c)}
occupied_high_c = {_f(c.occupied_high_c)}
unoccupied_low_c = {_f(c.unoccupied_low_c)}
unoccupied_high_c = {_f(c.unoccupied_high_c)}

[actuators]   # scaled from the 80 m2 office by floor area (max airflow also by gain density)
supply_airflow_min_occupied_m3s = {_f(a.supply_airflow_min_occupied_m3s)}
supply_airflow_max_m3s = {_f(a.supply_airflow_max_m3s)}
supply_temp_min_c = {_f(a.supply_temp_min_c)}
supply_temp_max_c = {_f(a.supply_temp_max_c)}
min_outdoor_airflow_m3s = {_f(a.min_outdoor_airflow_m3s)}     # {b.max_people} people x 2.5 L/s + {_f(b.floor_area_m2)} m2 x 0.3 L/s
"""


@dataclass
class FleetMember:
    """What `write_fleet` wrote for one site."""

    spec: FleetSite
    site_file: Path
    trend_dir: Path
    files: list[Path]
    rows: int
    report: dict[str, Any]
    seconds: float


@dataclass
class FleetResult:
    out_dir: Path
    sites: list[FleetMember] = field(default_factory=list)
    manifest: Path | None = None
    seconds: float = 0.0


def write_site_file(spec: FleetSite, sites_dir: Path) -> Path:
    """Write `sites_dir/<name>.toml` and check it loads; return its path."""
    sites_dir.mkdir(parents=True, exist_ok=True)
    path = sites_dir / f"{spec.name}.toml"
    path.write_text(spec.site_toml(), encoding="utf-8")
    load_site(path)  # a file the pipeline cannot read is a bug here, not later
    return path


def simulate_fleet_site(
    spec: FleetSite,
    days: int,
    out_dir: Path,
    start: dt.date | None = None,
    site: SiteConfig | None = None,
    truth_path: Path | None = None,
) -> Any:
    """Simulate one fleet site into `out_dir` (its trend folder); the SimulationResult."""
    from pipeline.virtual_site.simulate import DEFAULT_START, simulate_site

    if site is None:
        site = load_site_from_spec(spec)
    return simulate_site(
        days=days,
        weather=spec.weather,
        regime_change=spec.regime_change,
        out_dir=out_dir,
        seed=spec.seed,
        start=start or DEFAULT_START,
        trend_settings=spec.trend_settings(),
        truth_path=truth_path,
        site=site,
        building=spec.building,
        gains=spec.gains_config(),
        excitation_settings=spec.excitation_settings(),
    )


def load_site_from_spec(spec: FleetSite) -> SiteConfig:
    """The SiteConfig of a spec without writing it anywhere (validated like a file)."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="thermopilot-fleet-") as tmp:
        return load_site(write_site_file(spec, Path(tmp)))


def write_fleet(
    n: int,
    days: int,
    out_dir: str | Path,
    *,
    seed: int = 0,
    start: dt.date | None = None,
    regime_change: dt.date | None = dt.date(2025, 7, 1),
    specs: list[FleetSite] | None = None,
    truth: bool = False,
) -> FleetResult:
    """Simulate a fleet of `n` sites for `days` days each and write trends, site files and
    the manifest under `out_dir` (see the module docstring). `specs` overrides the draw.
    With `truth`, each site's ground truth goes to out_dir/<name>/../truth/<name>.parquet."""
    if days < 1:
        raise ValueError(f"days must be >= 1, got {days}")
    out = Path(out_dir)
    specs = specs if specs is not None else fleet_specs(n, seed, regime_change)
    names = [s.name for s in specs]
    if len(set(names)) != len(names) or SITES_FOLDER in names:
        raise ValueError(f"fleet site names must be unique and not {SITES_FOLDER!r}: {names}")
    t0 = time.perf_counter()
    result = FleetResult(out_dir=out)
    for spec in specs:
        t = time.perf_counter()
        site_file = write_site_file(spec, out / SITES_FOLDER)
        trend_dir = out / spec.name
        sim = simulate_fleet_site(
            spec,
            days,
            trend_dir,
            start=start,
            site=load_site(site_file),
            truth_path=out / "truth" / f"{spec.name}.parquet" if truth else None,
        )
        result.sites.append(
            FleetMember(
                spec=spec,
                site_file=site_file,
                trend_dir=trend_dir,
                files=sim.files,
                rows=sim.rows,
                report=sim.report,
                seconds=round(time.perf_counter() - t, 2),
            )
        )
    result.manifest = out / FLEET_MANIFEST
    manifest = {
        "days": days,
        "start": (start.isoformat() if start else None),
        "sites": [
            s.spec.to_json() | {"site_file": str(s.site_file.relative_to(out))}
            for s in result.sites
        ],
    }
    result.manifest.write_text(json.dumps(manifest, indent=2), encoding="utf-8")
    result.seconds = round(time.perf_counter() - t0, 2)
    return result


def load_fleet(out_dir: str | Path) -> list[FleetSite]:
    """The specs of a fleet written by `write_fleet` (from its fleet.json)."""
    data = json.loads((Path(out_dir) / FLEET_MANIFEST).read_text(encoding="utf-8"))
    return [
        FleetSite.from_json({k: v for k, v in d.items() if k != "site_file"}) for d in data["sites"]
    ]

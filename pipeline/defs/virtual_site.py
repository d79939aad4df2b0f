"""Ingest group: the EnergyPlus virtual site writes its raw BMS trends into the landing folder."""

import datetime as dt
from pathlib import Path
from typing import Any

import dagster as dg

from pipeline import paths, plots
from pipeline.defs.partitions import HEAVY_OP, SITES
from pipeline.defs.site_resource import SiteResource

VIRTUAL_SITE_NAME = "virtual-office"  # [site] name of sites/virtual_office.toml


class VirtualSiteConfig(dg.Config):
    """What to simulate; the defaults span a regime change in the middle (about 10 s)."""

    days: int = 120
    start: str = "2025-05-01"
    regime_change: str | None = None  # default: the site file's `heat_lamps` regime
    weather: str = "dulles"
    seed: int = 0
    economizer: bool = False
    excitation: bool = True


@dg.asset(
    group_name="ingest",
    kinds={"energyplus", "csv"},
    partitions_def=SITES,
    op_tags=HEAVY_OP,
    description="Raw BMS trend exports of the EnergyPlus virtual office under the "
    "Guideline-36-style baseline with excitation (long CSV: BMS point names, degF/CFM, "
    "change-of-value timestamps, noise, gaps and glitches), written to the site's landing "
    "folder. Metadata: the operating report (comfort, coil energy, peak load) and a plot.",
)
def virtual_site_trends(
    context: dg.AssetExecutionContext, config: VirtualSiteConfig, site: SiteResource
) -> dg.MaterializeResult:
    from pipeline.virtual_site.simulate import DEFAULT_REGIME_CHANGE, simulate_site

    cfg = site.load(context.partition_key)
    landing = paths.site_landing_dir(cfg.site.name)
    fleet = fleet_spec(site.path(cfg.site.name), cfg.site.name)
    if cfg.site.name != VIRTUAL_SITE_NAME and fleet is None:
        context.log.info(f"site {cfg.site.name!r} is a real site: nothing to simulate")
        return dg.MaterializeResult(metadata={"skipped": f"site {cfg.site.name} is not virtual"})
    if config.regime_change is not None:
        regime_change: dt.date | None = dt.date.fromisoformat(config.regime_change)
    else:
        lamps = [r for r in cfg.regimes if r.name == "heat_lamps"]
        regime_change = lamps[0].start_date.date() if lamps else DEFAULT_REGIME_CHANGE
    start = dt.date.fromisoformat(config.start)
    if fleet is not None:  # a building of a simulated fleet: its own climate, size and gains
        from dataclasses import replace

        from pipeline.virtual_site.fleet import simulate_fleet_site

        spec = replace(fleet, regime_change=regime_change)
        result = simulate_fleet_site(spec, config.days, landing, start=start, site=cfg)
    else:
        result = simulate_site(
            days=config.days,
            weather=config.weather,
            regime_change=regime_change,
            out_dir=landing,
            seed=config.seed,
            economizer=config.economizer,
            excitation=config.excitation,
            start=start,
        )
    context.log.info(
        f"simulated {config.days} days in {result.seconds['simulate']:.1f} s; "
        f"wrote {result.rows} rows in {len(result.files)} files to {landing}"
    )
    return dg.MaterializeResult(
        metadata=_simulation_metadata(result, config, landing, regime_change)
    )


def fleet_spec(site_file: Path, name: str) -> Any:
    """The FleetSite of `name` when its site file was written by `write_fleet` (a fleet.json
    beside the site files' folder lists it), else None."""
    from pipeline.virtual_site.fleet import FLEET_MANIFEST, load_fleet

    root = site_file.parent.parent
    if not (root / FLEET_MANIFEST).is_file():
        return None
    return next((s for s in load_fleet(root) if s.name == name), None)


def _simulation_metadata(
    result: Any, config: VirtualSiteConfig, landing: Path, regime_change: dt.date | None
) -> dict[str, Any]:
    from pipeline.virtual_site.report_view import report_markdown, zone_temperature_png

    rep = result.report
    plot = plots.markdown_image(
        zone_temperature_png(result.truth, max_days=14), "zone temperature vs bounds"
    )
    return {
        "landing_folder": dg.MetadataValue.path(str(landing)),
        "files": dg.MetadataValue.json([f.name for f in result.files]),
        "rows": dg.MetadataValue.int(result.rows),
        "days": dg.MetadataValue.int(config.days),
        "regime_change": str(regime_change) if regime_change else "none",
        "comfort_violation_ch_per_day": dg.MetadataValue.float(rep["comfort_violation_ch_per_day"]),
        "within_bounds_pct": dg.MetadataValue.float(rep["within_bounds_pct"]),
        "coil_energy_kwh": dg.MetadataValue.float(rep["coil_energy_kwh"]),
        "peak_coil_load_kw": dg.MetadataValue.float(rep["peak_coil_load_kw"]),
        "simulation_seconds": dg.MetadataValue.float(result.seconds["simulate"]),
        "report": dg.MetadataValue.json(rep),
        "report_by_month": dg.MetadataValue.md(report_markdown(rep)),
        "zone_temperature": dg.MetadataValue.md(
            "Zone temperature vs comfort bounds, last 14 days\n\n" + plot
        ),
    }

"""`thermopilot site simulate --days N [--weather NAME] [--regime-change DATE] --out DIR`:
run the EnergyPlus virtual site under the baseline and write its BMS trend exports.

`--fleet N` writes N different buildings instead (`pipeline.virtual_site.fleet`): each into
DIR/<site-name>/, with its site file in DIR/sites/<site-name>.toml and DIR/fleet.json."""

from __future__ import annotations

import argparse
import datetime as dt
from pathlib import Path
from typing import Any

from pipeline.cli import bounded_int, positive_float, seed, whole_days
from pipeline.cli.outputs import write_json


def _date_or_none(text: str) -> dt.date | None:
    if text.lower() in {"none", "never", "off"}:
        return None
    try:
        return dt.date.fromisoformat(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(
            f"expected a date YYYY-MM-DD or 'none', got {text!r}"
        ) from e


def _date(text: str) -> dt.date:
    try:
        return dt.date.fromisoformat(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected a date YYYY-MM-DD, got {text!r}") from e


def add_parser(sub: Any) -> None:
    from pipeline.virtual_site.simulate import DEFAULT_REGIME_CHANGE, DEFAULT_START

    site = sub.add_parser("site", help="the EnergyPlus virtual site")
    site_sub = site.add_subparsers(dest="site_command", required=True, metavar="SUBCOMMAND")
    p = site_sub.add_parser(
        "simulate",
        help="simulate the virtual office under the baseline and write BMS trend logs",
        description="Run the virtual office (EnergyPlus) under the Guideline-36-style baseline "
        "and write raw trend exports (long CSV, degF/CFM, change-of-value times).",
    )
    p.add_argument("--days", type=whole_days, required=True, metavar="N", help="days to simulate")
    p.add_argument(
        "--weather",
        default="dulles",
        metavar="NAME",
        help="shipped TMY3 file: dulles (default), chicago, tampa, golden, san_francisco, "
        "or a path to an .epw",
    )
    p.add_argument(
        "--regime-change",
        type=_date_or_none,
        default=DEFAULT_REGIME_CHANGE,
        metavar="DATE",
        help=f"occupants leave, heat lamps replace them (default {DEFAULT_REGIME_CHANGE}; "
        "'none' for no change)",
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the CSVs")
    p.add_argument(
        "--start",
        type=_date,
        default=DEFAULT_START,
        metavar="DATE",
        help=f"first simulated day (default {DEFAULT_START})",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of gains, excitation and logger")
    p.add_argument("--economizer", action="store_true", help="add a dry-bulb economizer")
    p.add_argument(
        "--no-excitation", action="store_true", help="the plain baseline, no perturbations"
    )
    p.add_argument(
        "--fleet",
        type=int,
        metavar="N",
        help="simulate N different buildings (climate, floor area, gains, seed) into "
        "DIR/<site-name>/ with a site file each in DIR/sites/ (--weather does not apply; "
        "--seed draws the fleet)",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="write the report as JSON here")
    p.add_argument("--truth", type=Path, metavar="PATH", help="also write the ground truth parquet")
    p.set_defaults(func=run)
    add_serve_bacnet(site_sub)


def add_serve_bacnet(site_sub: Any) -> None:
    from pipeline.virtual_site.simulate import SITE_FILE

    p = site_sub.add_parser(
        "serve-bacnet",
        help="run the virtual site as a BACnet/IP device on loopback (the virtual BMS)",
        description="Run the EnergyPlus virtual office as a BACnet/IP device in accelerated "
        "time: the objects of the site file's [bacnet] table, its own Guideline 36 at "
        "priority 16, a watchdog on the heartbeat, and injected faults. Prints one line when "
        "it answers, one per simulated hour, and its KPIs at the end.",
    )
    p.add_argument(
        "--site",
        type=Path,
        default=SITE_FILE,
        help="site file with [bacnet] (default: the virtual office)",
    )
    p.add_argument(
        "--start",
        type=_date,
        default=dt.date(2025, 8, 7),
        metavar="DATE",
        help="first simulated day (default 2025-08-07, the demo's first test day)",
    )
    p.add_argument(
        "--days", type=whole_days, default=2, metavar="N", help="days to run (default 2)"
    )
    p.add_argument(
        "--speed",
        type=positive_float,
        default=900.0,
        metavar="X",
        help="simulated seconds per wall second (default 900: one 15-min step a second)",
    )
    p.add_argument("--weather", default="dulles", metavar="NAME", help="TMY3 file (default dulles)")
    p.add_argument(
        "--regime-change",
        type=_date_or_none,
        default=dt.date(2025, 7, 1),
        metavar="DATE",
        help="heat lamps replace the occupants from DATE (default "
        "2025-07-01, as the demo's site; 'none' for no change)",
    )
    p.add_argument(
        "--address",
        metavar="HOST:PORT",
        help="where the device answers (default: [bacnet] device_address)",
    )
    p.add_argument(
        "--watchdog-steps",
        type=bounded_int(1, 10_000),
        default=2,
        metavar="N",
        help="steps without a heartbeat before the supervisor's priorities are "
        "released (default 2)",
    )
    p.add_argument(
        "--wait-for-supervisor",
        type=float,
        default=0.0,
        metavar="S",
        help="hold the first step until a supervisor's heartbeat arrives, at most "
        "S seconds (default 0: start at once)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:START:COUNT[:ARG]",
        help="inject a fault on steps START..START+COUNT-1: silent (no answers), "
        "garbage:..:ROLE (reads NaN), range:..:ROLE (out of range), flag:..:ROLE (status "
        "flags say fault), slow:..:MS; "
        "repeatable",
    )
    p.add_argument(
        "--no-read-multiple",
        action="store_true",
        help="reject ReadPropertyMultiple, as an older device does (serve then reads each point)",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write truth.parquet, writes.parquet and summary.json here",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON here")
    p.set_defaults(func=run_serve_bacnet)


def run_serve_bacnet(args: argparse.Namespace) -> int:
    import sys

    from pipeline.bms.virtual_device import (
        Fault,
        VirtualBmsError,
        VirtualBmsOptions,
        serve_virtual_bms,
    )
    from pipeline.cli import UsageError
    from pipeline.site.config import load_site
    from pipeline.virtual_site.engine import EnergyPlusError
    from pipeline.virtual_site.weather import resolve

    site = load_site(args.site)
    try:
        resolve(args.weather)
        faults = [Fault.parse(f) for f in args.fault]
        options = VirtualBmsOptions(
            start=args.start,
            days=args.days,
            speed=args.speed,
            weather=args.weather,
            regime_change=args.regime_change,
            address=args.address,
            watchdog_steps=args.watchdog_steps,
            wait_for_supervisor_s=args.wait_for_supervisor,
            read_multiple=not args.no_read_multiple,
            faults=faults,
        )
    except (ValueError, VirtualBmsError) as e:
        raise UsageError(str(e)) from e

    def ready(bms: Any, n_steps: int) -> None:
        print(
            f"virtual BMS: device {bms.bacnet.device_instance} answers on {bms.address}; "
            f"{n_steps} steps of {options.step_s:g} s from {args.start}",
            flush=True,
        )

    def hour(bms: Any, row: dict[str, Any]) -> None:
        who = row.get("supply_airflow_priority")
        print(
            f"{row['local_time']:%Y-%m-%d %H:%M} zone {row['zone_temp_c']:.2f} degC, supply "
            f"{row['supply_airflow_m3s']:.3f} m3/s at {row['supply_temp_c']:.1f} degC, "
            f"commanded at priority {who}",
            flush=True,
        )

    try:
        summary = serve_virtual_bms(site, options, args.out, on_ready=ready, on_hour=hour)
    except VirtualBmsError as e:
        raise UsageError(str(e)) from e
    except EnergyPlusError as e:
        raise UsageError(str(e).splitlines()[0] + " (see the EnergyPlus error file)") from e
    k = summary["kpis"]
    sup = summary["supervised_steps"]
    print(
        f"virtual BMS: {summary['steps']} steps, supervised {max(sup.values(), default=0)}; "
        f"electric {k.get('electric_kwh')} kWh, coil {k.get('coil_energy_kwh')} kWh, "
        f"violation {k.get('comfort_violation_ch_per_day')} degC*h/day",
        file=sys.stdout,
    )
    if args.json:
        write_json(args.json, summary)
        print(f"wrote {args.json}")
    return 0


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import UsageError
    from pipeline.virtual_site.engine import EnergyPlusError
    from pipeline.virtual_site.report_view import format_report
    from pipeline.virtual_site.simulate import simulate_site
    from pipeline.virtual_site.weather import resolve

    if args.days < 1:
        raise UsageError(f"--days must be at least 1, got {args.days}")
    if args.fleet is not None:
        return run_fleet(args)
    try:
        resolve(args.weather)
    except ValueError as e:
        raise UsageError(str(e)) from e
    if args.regime_change is not None and not (
        args.start <= args.regime_change < args.start + dt.timedelta(days=args.days)
    ):
        print(f"note: regime change {args.regime_change} is outside the simulated span")
    try:
        result = simulate_site(
            days=args.days,
            weather=args.weather,
            regime_change=args.regime_change,
            out_dir=args.out,
            seed=args.seed,
            economizer=args.economizer,
            excitation=not args.no_excitation,
            start=args.start,
            truth_path=args.truth,
        )
    except EnergyPlusError as e:
        raise UsageError(str(e).splitlines()[0] + " (see the EnergyPlus error file)") from e
    span = f"{args.start} + {args.days} days, weather {result.weather.name} ({result.weather.city})"
    print(f"simulated {span} in {result.seconds['simulate']:.1f} s")
    for f in result.files:
        print(f"wrote {f} ({f.stat().st_size / 1e3:.0f} kB)")
    print(f"{result.rows} trend rows in {len(result.files)} file(s)")
    if args.truth:
        print(f"wrote ground truth {args.truth}")
    print(format_report(result.report))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {**result.report, "files": [str(f) for f in result.files], "rows": result.rows}
        write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0


def run_fleet(args: argparse.Namespace) -> int:
    from pipeline.cli import UsageError
    from pipeline.virtual_site.engine import EnergyPlusError
    from pipeline.virtual_site.fleet import fleet_specs, write_fleet

    if args.fleet < 1:
        raise UsageError(f"--fleet must be at least 1, got {args.fleet}")
    if args.weather != "dulles":
        raise UsageError("--weather does not apply with --fleet (each site has its own climate)")
    if args.truth is not None:
        raise UsageError("--truth does not apply with --fleet (ground truth goes to DIR/truth/)")
    if args.economizer or args.no_excitation:
        raise UsageError("--economizer and --no-excitation do not apply with --fleet")
    specs = fleet_specs(args.fleet, seed=args.seed, regime_change=args.regime_change)
    try:
        result = write_fleet(
            args.fleet, args.days, args.out, start=args.start, specs=specs, truth=True
        )
    except EnergyPlusError as e:
        raise UsageError(str(e).splitlines()[0] + " (see the EnergyPlus error file)") from e
    for m in result.sites:
        b, rep = m.spec.building, m.report
        print(
            f"{m.spec.name}: {m.spec.weather} ({m.spec.timezone}), {b.floor_area_m2:.0f} m2, "
            f"up to {b.max_people} people, {args.days} days in {m.seconds:.1f} s: "
            f"{m.rows} rows in {len(m.files)} file(s) in {m.trend_dir}; "
            f"coil {rep['coil_energy_kwh']} kWh, violation {rep['comfort_violation_ch_per_day']} "
            "degC*h/day"
        )
        print(f"  site file {m.site_file}")
    print(f"wrote {result.manifest}; {len(result.sites)} sites in {result.seconds:.1f} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "sites": [
                {
                    **m.spec.to_json(),
                    "site_file": str(m.site_file),
                    "files": [str(f) for f in m.files],
                    "rows": m.rows,
                    "report": m.report,
                }
                for m in result.sites
            ],
            "seconds": result.seconds,
        }
        write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0

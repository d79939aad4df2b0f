"""The controller on the wire: `thermopilot serve` against the virtual BMS over BACnet/IP on
loopback, its step latency and its KPIs against the in-process closed loop.

    .venv/bin/python benchmarks/bench_serve.py [--bundle PATH] [--days 2] [--step-s 0.5]
        [--json PATH]

Default bundle: the demo's (state/deploy/virtual-office/current); without one, a bundle of a
briefly trained agent on the tests' synthetic zone. Both loops run the same bundle over the
same days (from 2025-08-07, the demo's first test day) with the same gains. The virtual BMS
holds its first step until serve's first heartbeat, and serve is stopped once the device has
run its last step, so every step is the supervisor's.

JSON: `step_p50_ms`, `step_p99_ms` (one step: read, act, write), `kpi_gap` (per KPI, the
relative difference (BACnet - in-process) / in-process), `kpi_gap_float32_peer` (the same
against an in-process loop that rounds readings and commands to float32, as BACnet's REAL
does), the KPIs of each loop, the supervised share.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import tempfile
import time
from pathlib import Path

import docs_page

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline import paths  # noqa: E402
from pipeline.services.ports import free_udp_port  # noqa: E402
from tests.bacnet_bench import SITE_FILE, site_file, start_bms, start_serve  # noqa: E402
from tests.processes import stop_group  # noqa: E402

KPIS = ("electric_kwh", "coil_energy_kwh", "comfort_violation_ch_per_day", "fan_energy_kwh", "cost")
PRECISE = ("electric_kwh", "coil_energy_kwh", "comfort_violation_ch_per_day", "fan_energy_kwh")
COMMANDS = ("supply_airflow_m3s", "outdoor_airflow_m3s", "supply_temp_c")


def precise(truth) -> dict:  # type: ignore[no-untyped-def]
    """The report's KPI formulas (virtual_site/report.py) without its rounding, so that a gap
    smaller than 0.01 kWh still shows."""
    import numpy as np

    from pipeline.constants import STEP_HOURS
    from pipeline.hvac.energy import Plant, electric_power_w, fan_power_w

    coil, q = truth["coil_load_w"].to_numpy(), truth["supply_airflow_m3s"].to_numpy()
    t, low, high = (truth[c].to_numpy() for c in ("zone_temp_c", "low_c", "high_c"))
    days = len(truth) * STEP_HOURS / 24
    return {
        "electric_kwh": float(electric_power_w(coil, q, Plant()).sum() * STEP_HOURS / 1000),
        "coil_energy_kwh": float(np.abs(coil).sum() * STEP_HOURS / 1000),
        "comfort_violation_ch_per_day": float(
            (np.maximum(low - t, 0) + np.maximum(t - high, 0)).sum() * STEP_HOURS / days
        ),
        "fan_energy_kwh": float(fan_power_w(q, Plant()).sum() * STEP_HOURS / 1000),
    }


def in_process(bundle: Path, start: dt.date, days: int, wire_precision: bool):  # type: ignore[no-untyped-def]
    from pipeline.bms.bundle_loop import BundleController
    from pipeline.deploy.runtime import load_controller
    from pipeline.site.config import load_site
    from pipeline.virtual_site.gains import GainsConfig, OfficeGains
    from pipeline.virtual_site.simulate import run_closed_loop

    site = load_site(SITE_FILE)
    return run_closed_loop(
        BundleController(load_controller(bundle), wire_precision=wire_precision),
        start=start,
        days=days,
        weather="dulles",
        gains=OfficeGains(GainsConfig(regime_change=dt.date(2025, 7, 1)), seed=0),
        comfort=site.comfort,
        limits=site.actuators,
    )


def report(truth) -> dict:  # type: ignore[no-untyped-def]
    from pipeline.site.config import load_site
    from pipeline.virtual_site.report import site_report

    rep = site_report(truth, tariff=load_site(SITE_FILE).tariff)
    return {k: rep[k] for k in KPIS}


def gap(wire: dict, peer: dict) -> dict:
    """(wire - peer) / peer per KPI; a difference where the peer's figure is 0."""
    return {
        k: float(f"{(wire[k] - peer[k]) / peer[k] if peer[k] else wire[k] - peer[k]:.3g}")
        for k in wire
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", type=Path)
    ap.add_argument("--days", type=int, default=2)
    ap.add_argument("--step-s", type=float, default=0.5, help="wall seconds per 15-min step")
    ap.add_argument("--start", type=dt.date.fromisoformat, default=dt.date(2025, 8, 7))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    demo = paths.state_dir() / "deploy" / "virtual-office" / "current"
    work = tempfile.TemporaryDirectory()
    folder = Path(work.name)
    bundle = args.bundle or (demo if demo.exists() else None)
    if bundle is None:
        from tests.control_fixtures import small_bundle

        bundle = small_bundle(folder / "bundle")
    port = free_udp_port()
    site = site_file(folder, port, poll_s=0.02, timeout_s=0.2)
    t0 = time.perf_counter()
    bms = start_bms(
        folder,
        site,
        port,
        args.step_s,
        "--wait-for-supervisor",
        "120",
        "--start",
        args.start.isoformat(),
        days=args.days,
    )
    serve = start_serve(folder, bundle, site, "--quiet", "--json", str(folder / "serve.json"))
    try:
        device = bms.wait(timeout_s=args.days * 96 * args.step_s + 300)
    finally:
        stop_group(serve)
        stop_group(bms.proc)
    wall = time.perf_counter() - t0
    served = json.loads((folder / "serve.json").read_text())
    wire_truth = bms.truth()
    plain = in_process(bundle, args.start, args.days, wire_precision=False)
    rounded = in_process(bundle, args.start, args.days, wire_precision=True)
    steps = device["steps"]
    out = {
        "bundle": "the demo's" if bundle == demo else str(bundle),
        "days": args.days,
        "start": args.start.isoformat(),
        "step_s": args.step_s,
        "steps": steps,
        "supervised_share": round(device["supervised_steps"]["supply_airflow"] / steps, 4),
        "decided_by": served["decided_by"],
        "step_p50_ms": served["step_p50_ms"],
        "step_p99_ms": served["step_p99_ms"],
        "step_max_ms": served["step_max_ms"],
        "kpi_gap": gap(precise(wire_truth), precise(plain)),
        "kpi_gap_float32_peer": gap(precise(wire_truth), precise(rounded)),
        "max_command_diff": {
            c: float(f"{abs(wire_truth[c] - plain[c]).max():.3g}") for c in COMMANDS
        },
        "kpis_over_bacnet": report(wire_truth),
        "kpis_in_process": report(plain),
        "wall_s": round(wall, 1),
    }
    print(json.dumps(out, indent=1))
    worst = max(abs(v) for v in out["kpi_gap"].values())
    print(f"p99 of a step < 50 ms: {out['step_p99_ms'] < 50}")
    print(f"largest KPI gap against the in-process loop: {worst:.3g} (bar: 0.02)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    docs_page.write(
        "bench_serve",
        "The controller on the wire: serve over BACnet/IP against the virtual BMS",
        out,
        notes="`kpi_gap`: (over BACnet - in process) / in process per KPI, unrounded (a "
        "difference where the in-process figure is 0); `kpi_gap_float32_peer`: the same "
        "against an in-process loop that rounds readings and commands to float32 as BACnet's "
        "REAL does; `max_command_diff`: the largest difference of a command in SI units over "
        "all steps. A step is the read, the decision and the writes.",
    )
    work.cleanup()


if __name__ == "__main__":
    main()

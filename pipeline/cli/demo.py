"""`thermopilot demo`: run the main job (`demo_job`) on the built-in virtual site in the project's
Dagster instance, then print what came out: the numbers, the registry, where things lie, the
seconds per asset, which steps were re-used from the cache, and how to open the UIs."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from pipeline import paths
from pipeline.cli.outputs import write_json


def add_parser(sub: Any) -> None:
    p = sub.add_parser("demo", help="run the whole demo job on the virtual site and summarise it")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON here")
    p.set_defaults(func=run)


def step_seconds(instance: Any, run_id: str) -> dict[str, float]:
    """Wall seconds of each step of the run, from its event log."""
    start: dict[str, float] = {}
    out: dict[str, float] = {}
    for entry in instance.all_logs(run_id):
        ev = entry.dagster_event
        if ev is None or ev.step_key is None:
            continue
        if ev.event_type_value == "STEP_START":
            start[ev.step_key] = entry.timestamp
        elif ev.event_type_value in ("STEP_SUCCESS", "STEP_FAILURE") and ev.step_key in start:
            out[ev.step_key] = round(entry.timestamp - start[ev.step_key], 1)
    return out


def _cached_steps(result: Any) -> list[str]:
    cached = []
    for m in result.get_asset_materialization_events():
        md = m.materialization.metadata
        if "cached" in md and md["cached"].value is True:
            cached.append(m.asset_key.to_user_string())
    return cached


def summary(
    values: dict[str, Any], seconds: dict[str, float], cached: list[str], wall: float
) -> dict[str, Any]:
    rep = values.get("consistency_report", {})
    ev = values.get("controller_evaluation", {})
    dep = values.get("deployable_controller", {})
    state = paths.state_dir()
    return {
        "mae_c": rep.get("mae_c"),
        "trv_ch": rep.get("trv_ch"),
        "wrong_sign_fraction": rep.get("wrong_sign_fraction"),
        "saving_fraction": ev.get("saving_fraction"),
        "agent_electric_kwh": ev.get("agent_electric_kwh"),
        "baseline_electric_kwh": ev.get("baseline_electric_kwh"),
        "cost_saving_fraction": ev.get("cost_saving_fraction"),
        "coil_saving_fraction": ev.get("coil_saving_fraction"),
        "prior_rules_saving_fraction": ev.get("prior_rules_saving_fraction"),
        "saving_fraction_vs_economizer": ev.get("saving_fraction_vs_economizer"),
        "agent_violation_ch_per_day": ev.get("agent_violation_ch_per_day"),
        "baseline_violation_ch_per_day": ev.get("baseline_violation_ch_per_day"),
        "controller_version": dep.get("version"),
        "controller_aliases": dep.get("aliases"),
        "pimodnn_aliases": dep.get("pimodnn_aliases"),
        "controller_decision": dep.get("decision"),
        # the registry gate's figures, bars and results (deploy/verdict.py), as in the UI
        "controller_verdict": dep.get("verdict"),
        "where": {
            "clean_15min": str(next((state / "clean").glob("*/clean_15min.parquet"), "")),
            "consistency_report": str(next((state / "models").glob("*/report/report.md"), "")),
            "evaluation": ev.get("report_dir"),
            "bundle": dep.get("bundle"),
            "mlflow": str(state / "mlflow"),
            "dagster_home": str(state / "dagster_home"),
        },
        "seconds_per_asset": seconds,
        "reused_from_cache": cached,
        "wall_seconds": round(wall, 1),
    }


def _print(s: dict[str, Any]) -> None:
    def fmt(v: Any, spec: str) -> str:
        return "n/a" if v is None else format(v, spec)

    rows = [
        ("zone model MAE (24 h rolling)", f"{fmt(s['mae_c'], '.3f')} degC"),
        (
            "TRV / wrong-sign share",
            f"{fmt(s['trv_ch'], '.3g')} degC*h / {fmt(s['wrong_sign_fraction'], '.2%')}",
        ),
        (
            "electric saving vs G36 + economizer",
            f"{fmt(s['saving_fraction'], '.1%')} ({fmt(s['agent_electric_kwh'], '.1f')} vs "
            f"{fmt(s['baseline_electric_kwh'], '.1f')} kWh; rules alone "
            f"{fmt(s['prior_rules_saving_fraction'], '.1%')})",
        ),
        (
            "cost / coil saving",
            f"{fmt(s['cost_saving_fraction'], '.1%')} / {fmt(s['coil_saving_fraction'], '.1%')}",
        ),
        (
            "violation agent / baseline",
            f"{fmt(s['agent_violation_ch_per_day'], '.3f')} / {fmt(s['baseline_violation_ch_per_day'], '.3f')} degC*h/day",
        ),
        ("controller version, aliases", f"{s['controller_version']} {s['controller_aliases']}"),
        ("zone model aliases", f"{s['pimodnn_aliases']}"),
        ("registry decision", f"{s['controller_decision']}"),
    ]
    width = max(len(r[0]) for r in rows)
    print("\n== ThermoPilot demo ==")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    if s.get("controller_verdict"):
        print("  the registry gate:")
        print("\n".join(f"    {line}" for line in s["controller_verdict"].splitlines()))
    print("  where:")
    for k, v in s["where"].items():
        print(f"    {k:<20} {v}")
    print(
        "  seconds per asset: " + ", ".join(f"{k} {v:g}" for k, v in s["seconds_per_asset"].items())
    )
    reused = ", ".join(s["reused_from_cache"]) or "nothing (first run)"
    print(f"  re-used from the cache: {reused}")
    print(f"  wall time: {s['wall_seconds']:.0f} s")
    print(
        "  look at it: `make ui` (Dagster UI http://localhost:3000, MLflow UI http://localhost:5000)"
    )


def run(args: argparse.Namespace) -> int:
    from pipeline.cli.state_runs import default_site, instance
    from pipeline.definitions import defs as load_defs
    from pipeline.defs.io_manager import JsonIOManager
    from pipeline.defs.partitions import register_sites

    t0 = time.perf_counter()
    defs = load_defs()
    inst = instance()
    site = default_site()
    register_sites(inst, [site])
    result = defs.resolve_job_def("demo_job").execute_in_process(
        instance=inst, partition_key=site, raise_on_error=False
    )
    io = JsonIOManager()
    names = ("consistency_report", "controller_evaluation", "deployable_controller")
    values = {}
    for n in names:
        import dagster as dg

        if io.has(dg.AssetKey(n), site):
            v = io.value(dg.AssetKey(n), site)
            values[n] = v if isinstance(v, dict) else v.to_dict()
    s = summary(
        values, step_seconds(inst, result.run_id), _cached_steps(result), time.perf_counter() - t0
    )
    s["site"] = site
    s["success"] = bool(result.success)
    _print(s)
    if args.json:
        write_json(args.json, s)
    if not result.success:
        failed = [str(e.step_key) for e in result.all_events if e.is_step_failure]
        print(
            f"thermopilot demo: the run did not end green ({', '.join(failed) or 'a blocking check failed'})",
            file=sys.stderr,
        )
        return 1
    return 0

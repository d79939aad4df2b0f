"""Does the controller pay on every building? N fleet buildings in different climates through
the whole chain at the demo's settings (simulation, clean table, PI-ModNN and its ensemble,
SAC, the closed loop), K agent seeds each, against Guideline 36 with its economizer.

    .venv/bin/python benchmarks/bench_fleet_control.py [--sites 3] [--seeds 3] [--json PATH]
        [--state DIR]

Each site is a partition of the same Dagster assets the demo runs (`thermopilot
evaluate-controller --seed S` for each seed, in process); the state (default
state/bench_fleet_control) keeps every fit, agent and evaluation, so a second run, or one
stopped half-way, re-uses what is done. Prints per site and seed the electric, coil and cost
saving, the violation, and the agent against the rules alone and the MPC; then the seed means
per site with the spread (max - min of the seeds' electric saving). Writes the JSON (`sites`,
`runs`), a plot (docs/figures/) and docs/benchmarks/bench_fleet_control.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import docs_page

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RUN_KEYS = (
    "saving_fraction",
    "coil_saving_fraction",
    "cost_saving_fraction",
    "agent_violation_ch_per_day",
    "baseline_violation_ch_per_day",
    "prior_rules_saving_fraction",
    "prior_rules_violation_ch_per_day",
    "mpc_saving_fraction",
    "mpc_violation_ch_per_day",
    "agent_guard_share",
)


def site_row(site: str, climate: str, runs: list[dict[str, Any]], limit: float) -> dict[str, Any]:
    """Seed means of one site, with the spread of the electric saving."""
    mean = {k: round(statistics.fmean(r[k] for r in runs), 4) for k in RUN_KEYS}
    savings = [r["saving_fraction"] for r in runs]
    return {
        "site": site,
        "climate": climate,
        **mean,
        "spread": round(max(savings) - min(savings), 4),
        "teachers": sorted({str(r.get("teacher")) for r in runs}),
        "seeds": len(runs),
        "comfort_rule_held": all(
            r["agent_violation_ch_per_day"] <= max(limit, r["baseline_violation_ch_per_day"])
            for r in runs
        ),
    }


def teacher_of(agent: Any) -> dict[str, Any]:
    """The teacher the run's agent ran on (margin K / prestart h / coast min) and its site
    trial's violation on the validation days."""
    t = getattr(agent, "teacher", None) or {}
    if not t:
        return {"teacher": "hand rules", "teacher_trial_violation_ch_per_day": None}
    s = t["settings"]
    trial = t.get("trial") or {}
    return {
        "teacher": f"{s['cool_margin_k']:g} / {s['prestart_hours']:g} / {s['coast_minutes']:g}",
        "teacher_trial_violation_ch_per_day": trial.get("violation_ch_per_day"),
    }


def plot(sites: list[dict[str, Any]], runs: list[dict[str, Any]]) -> bytes:
    import numpy as np

    from pipeline import plots

    fig, ax = plots.figure(8, 3.2, rows=1)
    a = ax[0, 0]
    x = np.arange(len(sites))
    for i, (key, label, color) in enumerate(
        (
            ("prior_rules_saving_fraction", "rules alone", "tab:blue"),
            ("mpc_saving_fraction", "MPC (CEM, 6 h)", "tab:green"),
            ("saving_fraction", "agent (seed mean)", "tab:red"),
        )
    ):
        a.bar(x + (i - 1) * 0.27, [100 * s[key] for s in sites], 0.27, color=color, label=label)
    for j, s in enumerate(sites):
        seeds = [100 * r["saving_fraction"] for r in runs if r["site"] == s["site"]]
        a.scatter([j + 0.27] * len(seeds), seeds, color="k", s=10, zorder=3)
    a.axhline(0, color="k", lw=0.6)
    a.set_xticks(x, [f"{s['site']}\n({s['climate']})" for s in sites], fontsize=7)
    a.set_ylabel("electric saving [%]\nvs G36 + economizer")
    a.legend(fontsize=7)
    return plots.png_bytes(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sites", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--state", type=Path, default=ROOT / "state" / "bench_fleet_control")
    ap.add_argument(
        "--from-json",
        type=Path,
        metavar="PATH",
        help="re-draw the table, plot and docs page from an earlier run's JSON (no runs)",
    )
    args = ap.parse_args()
    if args.from_json:
        done = json.loads(args.from_json.read_text())
        return report(done["sites"], done["runs"], done["seconds"], args, done.get("command"))
    if args.sites < 1 or args.seeds < 1:
        raise SystemExit("bench_fleet_control: --sites and --seeds must be at least 1")
    state = args.state.resolve()
    os.environ["THERMOPILOT_STATE"] = str(state)
    os.environ["DAGSTER_HOME"] = str(state / "dagster_home")
    os.environ["THERMOPILOT_SITES_DIR"] = str(state / "fleet" / "sites")
    os.environ.pop("THERMOPILOT_SITE", None)
    from pipeline.cli.fleet import write_sites
    from pipeline.cli.state_runs import materialize
    from pipeline.site.config import ControlSettings

    specs = write_sites(args.sites, 0, state / "fleet")
    limit = ControlSettings().max_violation_ch_per_day
    runs: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    print(f"{args.sites} site(s) x {args.seeds} seed(s), state {state}", flush=True)
    for spec in specs:
        for seed in range(args.seeds):
            t1 = time.perf_counter()
            out = materialize(
                "controller_evaluation", {"sac_agent": {"config": {"seed": seed}}}, site=spec.name
            )
            ev = out["values"]["controller_evaluation"]
            row = {"site": spec.name, "climate": spec.weather, "seed": seed}
            row |= {k: ev[k] for k in RUN_KEYS}
            row["days"] = f"{ev['dates'][0]}..{ev['dates'][-1]}"
            row |= teacher_of(out["values"].get("sac_agent"))
            row["seconds"] = round(time.perf_counter() - t1, 1)
            runs.append(row)
            print(
                f"  {spec.name} seed {seed}: electric {row['saving_fraction']:.1%} "
                f"(coil {row['coil_saving_fraction']:.1%}, cost "
                f"{row['cost_saving_fraction']:.1%}) at {row['agent_violation_ch_per_day']:.3f} "
                f"degC*h/day; rules {row['prior_rules_saving_fraction']:.1%}, MPC "
                f"{row['mpc_saving_fraction']:.1%}; {row['seconds']:.0f} s "
                f"({time.perf_counter() - t0:.0f} s in all)",
                flush=True,
            )
    sites = [
        site_row(s.name, s.weather, [r for r in runs if r["site"] == s.name], limit) for s in specs
    ]
    return report(sites, runs, round(time.perf_counter() - t0, 1), args, None)


def report(
    sites: list[dict[str, Any]],
    runs: list[dict[str, Any]],
    seconds: float,
    args: argparse.Namespace,
    command: str | None,
) -> int:
    """Print the site table; write the JSON, the plot and the docs page."""
    from pipeline.site.config import ControlSettings

    limit = ControlSettings().max_violation_ch_per_day
    lines = [
        "| site | climate | electric saving (seed mean) | spread | coil | cost | violation "
        "°C·h/day | baseline violation | rules alone | MPC | teacher | comfort rule |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        *[
            f"| {s['site']} | {s['climate']} | {s['saving_fraction']:.1%} | {s['spread']:.1%} | "
            f"{s['coil_saving_fraction']:.1%} | {s['cost_saving_fraction']:.1%} | "
            f"{s['agent_violation_ch_per_day']:.3f} | {s['baseline_violation_ch_per_day']:.3f} | "
            f"{s['prior_rules_saving_fraction']:.1%} | {s['mpc_saving_fraction']:.1%} | "
            f"{', '.join(s.get('teachers', []))} | "
            f"{'held' if s['comfort_rule_held'] else 'broken'} |"
            for s in sites
        ],
    ]
    print("\n".join(lines))
    command = command or " ".join(["bench_fleet_control.py", *sys.argv[1:]])
    result = {"sites": sites, "runs": runs, "seconds": seconds, "command": command}
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    # docs/benchmarks/ holds pages included into benchmarks.md (not built on their own), so the
    # figure goes where the built site serves it
    png = docs_page.PAGES.parent / "figures" / "bench_fleet_control.png"
    png.parent.mkdir(parents=True, exist_ok=True)
    png.write_bytes(plot(sites, runs))
    n_sites, n_seeds = len(sites), max((s["seeds"] for s in sites), default=0)
    docs_page.write(
        "bench_fleet_control",
        f"Fleet control: {n_sites} buildings x {n_seeds} agent seeds",
        {"seconds": seconds, "comfort_limit_ch_per_day": limit, "run as": command},
        notes="\n".join(
            [
                *lines,
                "",
                "Spread: max - min of the seeds' electric saving. The dots are the seeds. "
                "Teacher: the rules' margin under the upper bound (K) / optimal start (h) / "
                "coasting (min) the agents ran on, chosen in the model and passed by the site "
                "trial on the validation days.",
                "",
                "![fleet control](figures/bench_fleet_control.png)",
            ]
        ),
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

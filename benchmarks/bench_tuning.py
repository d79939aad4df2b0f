"""Defaults against tuned settings, on test MAE, for the real office and virtual buildings.

    .venv/bin/python benchmarks/bench_tuning.py [--buildings link-office,virtual-office,...]
        [--trials 100] [--timeout 720] [--workers 2] [--seeds 0,1,2] [--state DIR] [--json PATH]

For each building: `thermopilot tune` on the train/validation days (its own budget), then
`thermopilot fit --seeds` with the defaults and with `--tuned`, on the same 30/7/15 split. The
real office runs without the `[model.fit]` of its site file (what a new building gets). The
virtual office is the demo's (120 days from 2025-05-01, heat lamps from 2025-07-01, its current
regime fitted); the fleet buildings are `site simulate --fleet 3` over the same days, with
the same regime change.
The state (default state/bench_tuning) keeps the trends and every study: a second run re-uses
the studies (and says so) and re-fits only. Prints the table; writes the JSON and
docs/benchmarks/bench_tuning.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import docs_page

ROOT = Path(__file__).resolve().parents[1]
THERMOPILOT = ROOT / ".venv" / "bin" / "thermopilot"
SPLIT = ["--train-days", "30", "--val-days", "7", "--test-days", "15"]
BUILDINGS = ("link-office", "virtual-office", "fleet-02-tampa", "fleet-03-chicago")


def _run(args: list[str], env: dict[str, str], log: Path) -> None:
    with log.open("a") as f:
        f.write(f"$ thermopilot {' '.join(args)}\n")
        f.flush()
        rc = subprocess.run([str(THERMOPILOT), *args], env=env, stdout=f, stderr=f).returncode
    if rc != 0:
        raise SystemExit(f"bench_tuning: `thermopilot {' '.join(args)}` failed; see {log}")


def _inputs(
    name: str, state: Path, env: dict[str, str], log: Path
) -> tuple[Path, list[Path], list[str]]:
    """(site file, trend files, extra flags) of one building, simulated once into the state."""
    data = state / "data"
    if name == "link-office":
        from pipeline.datasets import link_office_csv

        csv = link_office_csv()
        if not csv.is_file():
            raise FileNotFoundError(f"{csv} (the real office's data, ../shared/data)")
        text = (ROOT / "sites" / "link_office.toml").read_text()
        site = state / "sites" / "link_office_untuned.toml"
        site.parent.mkdir(parents=True, exist_ok=True)
        site.write_text(text.split("[model.fit]")[0])  # no hand settings: a new building's lot
        return site, [csv], []
    if name == "virtual-office":
        out = data / "virtual-office"
        if not any(out.glob("*.csv")):
            _run(
                ["site", "simulate", "--days", "120", "--start", "2025-05-01", "--out", str(out)],
                env,
                log,
            )
        return (
            ROOT / "sites" / "virtual_office.toml",
            sorted(out.glob("*.csv")),
            ["--regime", "heat_lamps"],
        )
    out = data / "fleet"
    if not (out / "sites").is_dir():
        days = ["--days", "120", "--start", "2025-05-01"]
        _run(["site", "simulate", "--fleet", "3", *days, "--out", str(out)], env, log)
    site = out / "sites" / f"{name}.toml"
    if not site.is_file():
        raise FileNotFoundError(f"{site}: not a building of the simulated fleet")
    return site, sorted((out / name).glob("*.csv")), ["--regime", "heat_lamps"]


def _mean_line(fit: dict[str, Any]) -> dict[str, Any]:
    runs = fit["runs"]
    return {
        "mae_c": round(fit["mean"]["mae_c"], 4),
        "mae_spread_c": round(fit["spread"]["mae_c"], 4),
        "mae_by_seed_c": {str(r["seed"]): round(r["mae_c"], 4) for r in runs},
        "max_trv_ch": max(r["trv_ch"] for r in runs),
        "max_wrong_sign_fraction": max(r["wrong_sign_fraction"] or 0.0 for r in runs),
    }


def building(
    name: str, args: argparse.Namespace, state: Path, env: dict[str, str]
) -> dict[str, Any]:
    log = state / "logs" / f"{name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    site, files, extra = _inputs(name, state, env, log)
    common = ["--site", str(site), "--data", *map(str, files), *SPLIT, *extra]
    out = state / "out" / name
    out.mkdir(parents=True, exist_ok=True)
    budget = ["--trials", str(args.trials), "--workers", str(args.workers)]
    budget += ["--timeout", str(args.timeout)] if args.timeout else []
    t0 = time.perf_counter()
    _run(["tune", *common, *budget, "--json", str(out / "tune.json")], env, log)
    tune_wall = time.perf_counter() - t0
    seeds = ["--seeds", args.seeds, "--workers", str(args.workers), "--quiet"]
    _run(["fit", *common, *seeds, "--json", str(out / "defaults.json")], env, log)
    _run(["fit", *common, *seeds, "--tuned", "--json", str(out / "tuned.json")], env, log)
    tune = json.loads((out / "tune.json").read_text())
    defaults = _mean_line(json.loads((out / "defaults.json").read_text()))
    tuned = _mean_line(json.loads((out / "tuned.json").read_text()))
    return {
        "building": name,
        "tuning_seconds": tune["study_seconds"],
        "this_run_tune_seconds": round(tune_wall, 1),
        "study_reused": tune["reused_trials"] > 0,
        "trials": tune["n_trials"],
        "pruned": tune["n_pruned"],
        "val_mae_tuned_c": tune["best_value_c"],
        "best_params": tune["best_params"],
        "defaults": defaults,
        "tuned": tuned,
        "ratio": round(tuned["mae_c"] / defaults["mae_c"], 3),
    }


def table(rows: list[dict[str, Any]], seeds: str) -> str:
    lines = [
        "| building | tuning (trials, pruned) | test MAE defaults °C | test MAE tuned °C | tuned / defaults | worst TRV, wrong sign |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        d, t = r["defaults"], r["tuned"]
        worst_trv = max(d["max_trv_ch"], t["max_trv_ch"])
        worst_sign = max(d["max_wrong_sign_fraction"], t["max_wrong_sign_fraction"])
        lines.append(
            f"| {r['building']} | {r['tuning_seconds'] / 60:.1f} min ({r['trials']}, {r['pruned']}) "
            f"| {d['mae_c']:.3f} ± {d['mae_spread_c']:.3f} | {t['mae_c']:.3f} ± {t['mae_spread_c']:.3f} "
            f"| {r['ratio']:.2f} | {worst_trv:g}, {worst_sign:.2%} |"
        )
    lines.append("")
    lines.append(
        f"Seeds {seeds}: mean ± standard deviation over the seeds; the test span is "
        "never read by the study. Tuning time: the study's own wall time, 2 cores."
    )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--buildings", default=",".join(BUILDINGS))
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--timeout", type=float, default=720.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--state", type=Path, default=ROOT / "state" / "bench_tuning")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    state = args.state.resolve()
    env = {**os.environ, "THERMOPILOT_STATE": str(state)}
    sys.path.insert(0, str(ROOT))
    rows = []
    t0 = time.perf_counter()
    for name in args.buildings.split(","):
        try:
            row = building(name.strip(), args, state, env)
        except FileNotFoundError as e:
            print(f"{name}: skipped, missing {e}", flush=True)
            continue
        rows.append(row)
        d, t = row["defaults"], row["tuned"]
        print(
            f"{name}: tuning {row['tuning_seconds']:.0f} s ({row['trials']} trials, "
            f"{'re-used' if row['study_reused'] else 'new'}); test MAE defaults {d['mae_c']:.3f} "
            f"-> tuned {t['mae_c']:.3f} C (x{row['ratio']:.2f}); seeds {t['mae_by_seed_c']}",
            flush=True,
        )
    md = table(rows, args.seeds)
    print(md)
    results = {"buildings": rows, "seconds": round(time.perf_counter() - t0, 1)}
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    docs_page.write_markdown(
        "bench_tuning",
        "Zone-model tuning: defaults against settings chosen on validation",
        md,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

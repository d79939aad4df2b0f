"""Choose the rules' cooling loop (`hvac/prior_policy.py`: PriorSettings' cool_margin_k and
cool_gain) on the days the agent is trained and validated on, never the test days: the rules
alone run in closed loop on the virtual site over the train and validation spans, once per
setting, beside Guideline 36 with its economizer on the same days.

    .venv/bin/python benchmarks/choose_rules.py [--site sites/virtual_office.toml]
        [--margins 0.1,0.15,0.2,0.25] [--gains 0.5,0.7,1.0,1.4] [--json PATH] [--no-page]

Run after `make demo` (it reads the demo's state: the clean table's spans; THERMOPILOT_STATE
picks another state, e.g. bench_fleet_control's with a fleet site file). The choice: the
largest electric saving among the settings whose violation is at most a tenth of the comfort
limit (the test days can be hotter than any validation day: the margin is for them).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from train_days import publish, saving, train_validation_plan

from pipeline.control.closed_loop import baselines, kpis, run_on_site
from pipeline.hvac.policy_controller import PolicyController
from pipeline.hvac.prior_policy import PriorSettings, prior_action
from pipeline.site.config import load_site


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", default="sites/virtual_office.toml")
    ap.add_argument("--margins", type=floats, default=floats("0.1,0.15,0.2,0.25"))
    ap.add_argument("--gains", type=floats, default=floats("0.5,0.7,1.0,1.4"))
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-page", action="store_true", help="do not rewrite the docs page")
    args = ap.parse_args()
    site = load_site(args.site)
    plan = train_validation_plan(site, args.site)
    print(f"{plan.days} train and validation days {plan.dates[0]} .. {plan.dates[-1]}", flush=True)
    t0 = time.perf_counter()
    base = kpis(run_on_site(baselines(site)["baseline"], site, plan), site)
    limit = max(site.control.max_violation_ch_per_day, base["comfort_violation_ch_per_day"])
    table = []
    for margin in args.margins:
        for gain in args.gains:
            s = replace(PriorSettings(), cool_margin_k=margin, cool_gain=gain)
            rules = PolicyController(
                lambda o, s=s: prior_action(o, site.comfort, site.actuators, s),
                site.comfort,
                site.actuators,
            )
            k = kpis(run_on_site(rules, site, plan), site)
            table.append(
                {
                    "cool_margin_k": margin,
                    "cool_gain": gain,
                    "saving_fraction": saving(k["electric_kwh"], base["electric_kwh"]),
                    "violation_ch_per_day": k["comfort_violation_ch_per_day"],
                    "electric_kwh": k["electric_kwh"],
                }
            )
            print(
                f"  margin {margin:g} K, gain {gain:g}: {table[-1]['saving_fraction']:.1%} at "
                f"{table[-1]['violation_ch_per_day']:.3f} ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    ok = [r for r in table if r["violation_ch_per_day"] <= 0.1 * limit]
    chosen = max(ok, key=lambda r: r["saving_fraction"]) if ok else None
    now = PriorSettings()
    lines = [
        f"{plan.days} train and validation days {plan.dates[0]} .. {plan.dates[-1]}; G36 with "
        f"its economizer {base['electric_kwh']:.1f} kWh; comfort limit {limit:.3f} degC*h/day, "
        f"a tenth of it {0.1 * limit:.3f}. The code's defaults: margin {now.cool_margin_k:g} K, "
        f"gain {now.cool_gain:g}.",
        "",
        "| margin K | gain | electric saving | violation degC*h/day |",
        "| --- | --- | --- | --- |",
    ]
    for r in table:
        mark = " (chosen)" if r is chosen else ""
        lines.append(
            f"| {r['cool_margin_k']:g}{mark} | {r['cool_gain']:g} | {r['saving_fraction']:.1%} | "
            f"{r['violation_ch_per_day']:.3f} |"
        )
    print("\n".join(lines))
    pick = None if chosen is None else {k: chosen[k] for k in ("cool_margin_k", "cool_gain")}
    out = {
        "days": plan.dates,
        "baseline_electric_kwh": base["electric_kwh"],
        "comfort_limit_ch_per_day": limit,
        "rows": table,
        "chosen": pick,
    }
    publish(
        args,
        out,
        "choose_rules",
        "The rules' cooling loop, chosen on the train and validation days",
        {"chosen": pick, "seconds": round(time.perf_counter() - t0, 1)},
        lines,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Choose `[control] comfort_guard_k` on the days the agent was trained and validated on,
never the test days: the state's agent runs in closed loop on the virtual site over the train
and validation spans, once per guard band, beside Guideline 36 with its economizer and the rules
alone on the same days.

    .venv/bin/python benchmarks/choose_comfort_guard.py [--site sites/virtual_office.toml]
        [--bands 0,0.1,0.2,0.3,0.4] [--json PATH] [--no-page]

Run after `make demo` (it reads the demo's state: the clean table, the spans and the agent;
THERMOPILOT_STATE picks another state, e.g. bench_fleet_control's with a fleet site file).
The choice: the largest electric saving at the comfort rule; among bands within 0.5 % of it,
the widest (the guard is there for the days validation did not see).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from train_days import handoff, publish, saving, train_validation_plan

from pipeline.control.closed_loop import baselines, kpis, rules_controller, run_on_site
from pipeline.hvac.policy_controller import PolicyController
from pipeline.site.config import load_site


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", default="sites/virtual_office.toml")
    ap.add_argument("--bands", default="0,0.1,0.2,0.3,0.4")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-page", action="store_true", help="do not rewrite the docs page")
    args = ap.parse_args()
    from pipeline.control.build import agent_rules, load_policy

    site = load_site(args.site)
    agent = handoff("sac_agent", site.site.name)
    plan = train_validation_plan(site, args.site)
    print(f"{plan.days} train and validation days {plan.dates[0]} .. {plan.dates[-1]}", flush=True)
    limit = site.control.max_violation_ch_per_day
    rows: dict[str, dict] = {}
    t0 = time.perf_counter()
    base = kpis(run_on_site(baselines(site)["baseline"], site, plan), site)
    rows["rules alone"] = kpis(run_on_site(rules_controller(site), site, plan), site)
    policy = load_policy(agent, site)
    for band in [float(b) for b in args.bands.split(",")]:
        c = PolicyController(policy, site.comfort, site.actuators, band, agent_rules(agent))
        k = kpis(run_on_site(c, site, plan), site)
        rows[f"agent, guard {band:g} K"] = k | {"guard_share": round(c.guarded / c.steps, 4)}
        print(f"  band {band:g}: done ({time.perf_counter() - t0:.0f} s)", flush=True)
    limit = max(limit, base["comfort_violation_ch_per_day"])
    table = []
    for label, k in rows.items():
        table.append(
            {
                "controller": label,
                "saving_fraction": saving(k["electric_kwh"], base["electric_kwh"]),
                "violation_ch_per_day": k["comfort_violation_ch_per_day"],
                "electric_kwh": k["electric_kwh"],
                "guard_share": k.get("guard_share"),
            }
        )
    ok = [r for r in table if r["guard_share"] is not None and r["violation_ch_per_day"] <= limit]
    chosen = None
    if ok:
        best = max(r["saving_fraction"] for r in ok)
        chosen = max(
            (r for r in ok if r["saving_fraction"] >= best - 0.005),
            key=lambda r: float(r["controller"].split()[2]),
        )["controller"]
    lines = [
        f"{plan.days} train and validation days {plan.dates[0]} .. {plan.dates[-1]}; G36 with "
        f"its economizer {base['electric_kwh']:.1f} kWh; comfort limit {limit:.3f} degC*h/day.",
        "",
        "| controller | electric saving | violation degC*h/day | guard share |",
        "| --- | --- | --- | --- |",
    ]
    for r in table:
        share = "" if r["guard_share"] is None else f"{r['guard_share']:.1%}"
        mark = " (chosen)" if r["controller"] == chosen else ""
        lines.append(
            f"| {r['controller']}{mark} | {r['saving_fraction']:.1%} | "
            f"{r['violation_ch_per_day']:.3f} | {share} |"
        )
    print("\n".join(lines))
    out = {
        "days": plan.dates,
        "baseline_electric_kwh": base["electric_kwh"],
        "comfort_limit_ch_per_day": limit,
        "rows": table,
        "chosen": chosen,
        "agent": agent.key,
    }
    publish(
        args,
        out,
        "choose_comfort_guard",
        "The comfort guard's band, chosen on the train and validation days",
        {"chosen": chosen, "agent": agent.key, "seconds": round(time.perf_counter() - t0, 1)},
        lines,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Choose the agent's action parametrisation and training settings (control/sac.py SacConfig:
prior, the hand rules or its teacher; residual_scale, margin_c, prior_weight) on the days the
agent is trained and validated on, never the test days: each setting's agent is trained in the
demo state's ensemble, then run in closed loop on the virtual site over the train and
validation spans (with the site's comfort guard), beside Guideline 36 with its economizer, the
hand rules alone and, for an agent with a teacher, that teacher alone (what SAC adds to it).

    .venv/bin/python benchmarks/choose_agent.py [--site sites/virtual_office.toml]
        [--configs JSON] [--json PATH] [--no-page]

Run after `make demo` (it reads the demo's state; the agents are cached under
state/choose_agent/). `--configs` is an object of label -> SacConfig fields; the default is
the grid below. The choice: the agent with the largest electric saving at the comfort rule.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from train_days import handoff, publish, saving, train_validation_plan

from pipeline import paths
from pipeline.control.build import agent_rules, build_agent, load_policy
from pipeline.control.closed_loop import baselines, kpis, run_on_site
from pipeline.control.sac import SacConfig
from pipeline.defs.handoff import clean_frame
from pipeline.hvac.policy_controller import PolicyController
from pipeline.hvac.prior_policy import prior_action
from pipeline.site.config import load_site

GRID: dict[str, dict[str, Any]] = {
    # the earlier choice: a residual on the hand rules, pulled towards them
    "on the hand rules, margin 0.1 (before)": {"prior": "rules"},
    "on its teacher, margin 0.1": {},
    "on its teacher, margin 0": {"margin_c": 0.0},
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", default="sites/virtual_office.toml")
    ap.add_argument("--configs", type=json.loads, default=GRID)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-page", action="store_true", help="do not rewrite the docs page")
    args = ap.parse_args()
    site = load_site(args.site)
    name = site.site.name
    rw, ensemble = handoff("regime_windows", name), handoff("pimodnn_ensemble", name)
    table_ref = handoff("clean_15min", name)
    clean = clean_frame(table_ref)  # type: ignore[arg-type]
    plan = train_validation_plan(site, args.site)
    print(f"{plan.days} train and validation days {plan.dates[0]} .. {plan.dates[-1]}", flush=True)
    t0 = time.perf_counter()
    base = kpis(run_on_site(baselines(site)["baseline"], site, plan), site)
    limit = max(site.control.max_violation_ch_per_day, base["comfort_violation_ch_per_day"])
    rules = PolicyController(
        lambda o: prior_action(o, site.comfort, site.actuators), site.comfort, site.actuators
    )
    runs = {"rules alone": kpis(run_on_site(rules, site, plan), site)}
    seconds: dict[str, float] = {}
    teachers: dict[str, Any] = {}
    for label, fields in args.configs.items():
        t1 = time.perf_counter()
        ref = build_agent(
            clean,
            rw.spans,  # type: ignore[attr-defined]
            site,
            ensemble,  # type: ignore[arg-type]
            SacConfig(**fields),
            paths.state_dir() / "choose_agent",
            table_ref.sha256,  # type: ignore[attr-defined]
            report=lambda line: None,
        )
        rules = agent_rules(ref)
        agent = PolicyController(
            load_policy(ref, site),
            site.comfort,
            site.actuators,
            site.control.comfort_guard_k,
            rules,
        )
        runs[label] = kpis(run_on_site(agent, site, plan), site)
        if rules is not None:  # what SAC adds to its teacher: the teacher alone, beside it
            alone = PolicyController(
                lambda o, s=rules: prior_action(o, site.comfort, site.actuators, s),
                site.comfort,
                site.actuators,
            )
            runs[f"{label}: its teacher alone"] = kpis(run_on_site(alone, site, plan), site)
            teachers[label] = ref.teacher["settings"]  # type: ignore[index]
        seconds[label] = round(time.perf_counter() - t1, 1)
        print(f"  {label}: done ({time.perf_counter() - t0:.0f} s)", flush=True)
    table = [
        {
            "controller": label,
            "saving_fraction": saving(k["electric_kwh"], base["electric_kwh"]),
            "violation_ch_per_day": k["comfort_violation_ch_per_day"],
            "electric_kwh": k["electric_kwh"],
        }
        for label, k in runs.items()
    ]
    ok = [
        r
        for r in table[1:]
        if r["violation_ch_per_day"] <= limit and r["controller"] in args.configs
    ]
    chosen = max(ok, key=lambda r: r["saving_fraction"])["controller"] if ok else None
    lines = [
        f"{plan.days} train and validation days {plan.dates[0]} .. {plan.dates[-1]}; G36 with "
        f"its economizer {base['electric_kwh']:.1f} kWh; comfort limit {limit:.3f} degC*h/day. "
        "Each agent: the demo's SAC budget, seed 0, the best held-out checkpoint.",
        "",
        "| controller | electric saving | violation degC*h/day |",
        "| --- | --- | --- |",
    ]
    for r in table:
        mark = " (chosen)" if r["controller"] == chosen else ""
        lines.append(
            f"| {r['controller']}{mark} | {r['saving_fraction']:.1%} | "
            f"{r['violation_ch_per_day']:.3f} |"
        )
    print("\n".join(lines))
    out = {"days": plan.dates, "baseline_electric_kwh": base["electric_kwh"], "rows": table}
    out |= {"chosen": chosen, "configs": args.configs, "seconds": seconds, "teachers": teachers}
    publish(
        args,
        out,
        "choose_agent",
        "The agent's action and training settings, chosen on the train and validation days",
        {"chosen": chosen, "seconds": round(time.perf_counter() - t0, 1)},
        lines,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

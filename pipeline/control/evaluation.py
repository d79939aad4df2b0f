"""The evaluation of a trained agent from the pipeline's state: which days, which gains, the
JSON contract of `thermopilot evaluate-controller`, and the report page (the paper's Figures
11-13 in spirit: temperatures against the bounds, coil load, daily energy bars)."""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline import plots
from pipeline.control.closed_loop import EvaluationPlan, evaluate_agent, first_test_day
from pipeline.control.refs import AgentRef, EnsembleRef
from pipeline.modnn.windows import RegimeWindows
from pipeline.site.config import SiteConfig


def comfort_limit(evaluation: dict[str, Any], site: SiteConfig) -> float:
    """The comfort rule: at most max(baseline, [control] max_violation_ch_per_day)."""
    return max(evaluation["baseline_violation_ch_per_day"], site.control.max_violation_ch_per_day)


def regime_start(site: SiteConfig, regime: str) -> dt.date | None:
    """The virtual site's gains switch at the regime's declared start (None: never)."""
    for r in site.regimes:
        if r.name == regime:
            return r.start_date.date()
    return None


def plan_for(rw: RegimeWindows, site: SiteConfig, days: int, weather: str) -> EvaluationPlan:
    return EvaluationPlan(
        start=first_test_day(rw.spans, site.site.timezone),
        days=days,
        weather=weather,
        regime_change=regime_start(site, rw.regime),
    )


def fleet_plan(plan: EvaluationPlan, fleet_site: Any) -> EvaluationPlan:
    """`plan` in a fleet building (a virtual_site.fleet.FleetSite): its climate, geometry and
    gains; unchanged for None (the reference office)."""
    if fleet_site is None:
        return plan
    return replace(
        plan,
        weather=fleet_site.weather,
        building=fleet_site.building,
        gains=fleet_site.gains_config(plan.regime_change),
        gains_seed=fleet_site.seed,
    )


def training_range(clean: pd.DataFrame, rw: RegimeWindows) -> tuple[float, float]:
    """Outdoor temperatures the agent's episodes saw (train and validation spans)."""
    rows = clean.iloc[rw.spans.train.start : rw.spans.val.stop]["outdoor_temp_c"]
    return float(rows.min()), float(rows.max())


def evaluate_state(
    clean: pd.DataFrame,
    rw: RegimeWindows,
    site: SiteConfig,
    ensemble: EnsembleRef,
    agent: AgentRef,
    days: int,
    weather: str,
    out_dir: Path,
    fleet_site: Any = None,
    report: Any = None,
) -> tuple[dict[str, Any], str, bool]:
    """(the evaluation JSON, its report page, whether it came from the cache). `fleet_site`
    (a virtual_site.fleet.FleetSite): run that building, in its climate, with its gains."""
    from pipeline.control.build import agent_rules, load_policy
    from pipeline.control.refs import config_key
    from pipeline.modnn.io import load_bundle

    plan = fleet_plan(plan_for(rw, site, days, weather), fleet_site)
    fleet_key: list[Any] = [fleet_site.to_json()] if fleet_site is not None else []
    key = config_key(
        agent.key, ensemble.key, plan.start, days, weather, site.control.model_dump(), *fleet_key
    )
    cached = out_dir / key / "evaluation.json"
    if cached.exists():  # the same agent on the same days: the same closed loop
        out = json.loads(cached.read_text())
        return out, report_markdown(out), True
    members = [load_bundle(d) for d in ensemble.bundle_dirs]
    out = evaluate_agent(
        load_policy(agent, site),
        members[0],
        clean,
        site,
        plan,
        training_range(clean, rw),
        ensemble=members,
        report=report or (lambda line: None),
        rules=agent_rules(agent),
    )
    out["comfort_limit_ch_per_day"] = comfort_limit(out, site)
    out |= comfort_days(out)
    out["agent"] = {"key": agent.key, "config": agent.config}
    where = out_dir / key
    where.mkdir(parents=True, exist_ok=True)
    out["report_dir"] = str(where)
    png = plots.save_png(daily_energy_png(out), where / "daily_energy.png")
    md = report_markdown(out)
    (where / "evaluation.md").write_text(md + "\n\n![daily electricity](daily_energy.png)\n")
    (where / "evaluation.json").write_text(json.dumps(out, indent=1, default=str))
    return out, md + "\n\n" + plots.markdown_image(png.read_bytes(), "daily energy"), False


def comfort_days(out: dict[str, Any]) -> dict[str, Any]:
    """The agent's comfort day by day against the limit: the worst day and the days over it
    (an average can hide a bad day)."""
    limit = out["comfort_limit_ch_per_day"]
    days = [(d["date"], d["agent_violation_ch"]) for d in out["per_day"]]
    worst = max(days, key=lambda d: d[1]) if days else ("", 0.0)
    return {
        "agent_worst_day_violation_ch": worst[1],
        "agent_worst_day": worst[0],
        "agent_days_over_limit": [d for d, v in days if v > limit],
    }


ROWS = (
    ("baseline", "G36 + economizer (baseline)", "tab:gray"),
    ("g36_no_economizer", "G36, economizer off", "tab:olive"),
    ("prior_rules", "rules alone", "tab:blue"),
    ("mpc", "MPC (CEM, 6 h)", "tab:green"),
    ("agent", "agent", "tab:red"),
)


def daily_energy_png(out: dict[str, Any]) -> bytes:
    """Daily electricity by component (coil over its COP, fan) for each controller, and
    comfort per day against the limit."""
    days = pd.DataFrame(out["per_day"])
    rows = [r for r in ROWS if f"{r[0]}_electric_kwh" in days]
    fig, ax = plots.figure(11, 3.2, rows=2)
    x = np.arange(len(days))
    width = 0.8 / len(rows)
    for i, (name, label, color) in enumerate(rows):
        off = x + (i - (len(rows) - 1) / 2) * width
        fan = days[f"{name}_fan_kwh"]
        coil = days[f"{name}_electric_kwh"] - fan
        ax[0, 0].bar(off, coil, width, color=color, label=f"{label}: coil")
        ax[0, 0].bar(off, fan, width, bottom=coil, color=color, alpha=0.45, hatch="//")
        ax[1, 0].bar(off, days[f"{name}_violation_ch"], width, color=color)
    ax[0, 0].set_ylabel("electricity [kWh/day]\n(hatched: fan)")
    ax[0, 0].legend(fontsize=7, ncol=len(rows))
    limit = out.get("comfort_limit_ch_per_day")
    if limit is not None:
        ax[1, 0].axhline(limit, color="k", lw=0.8, ls="--", label=f"limit {limit:.2f} °C·h/day")
        ax[1, 0].legend(fontsize=7)
    ax[1, 0].set_ylabel("violation [°C·h/day]")
    ax[1, 0].set_xticks(x, [d[5:] for d in days["date"]], rotation=45, fontsize=7)
    return plots.png_bytes(fig)


def report_markdown(out: dict[str, Any]) -> str:
    k = out["kpis"]
    names = dict((n, label) for n, label, _ in ROWS)
    rows = [
        f"| {names.get(name, name)} | {v['electric_kwh']:.1f} | {v['cost']:.2f} | "
        f"{v['peak_electric_kw']:.2f} | {v['comfort_violation_ch_per_day']:.3f} | "
        f"{v['coil_energy_kwh']:.1f} | {v['fan_energy_kwh']:.1f} | {v['fan_hours']:.0f} | "
        f"{v['co2_kg']:.1f} |"
        for name, v in k.items()
    ]
    gap = out["model_gap"]
    a = out["assumptions"]
    limit = out["comfort_limit_ch_per_day"]
    over = out.get("agent_days_over_limit", [])
    return "\n".join(
        [
            f"# Closed loop on the virtual site, {out['dates'][0]} .. {out['dates'][-1]} ({out['days']} days)",
            "",
            f"- **electricity saving against Guideline 36 with its economizer: "
            f"{out['saving_fraction']:.1%}** ({out['agent_electric_kwh']:.1f} against "
            f"{out['baseline_electric_kwh']:.1f} kWh); cost {out['cost_saving_fraction']:.1%}, "
            f"coil energy {out['coil_saving_fraction']:.1%}",
            f"- against Guideline 36 with its economizer off: {out['g36_no_economizer_saving_fraction']:.1%}",
            f"- the rules the actor was regularised towards, alone: "
            f"{out['prior_rules_saving_fraction']:.1%} at {out['prior_rules_violation_ch_per_day']:.3f} "
            f"°C·h/day (the agent against them: {out['saving_fraction_vs_prior_rules']:.1%})",
            *(
                [
                    f"- the model-predictive peer (cross-entropy MPC over the same ensemble, "
                    f"{out['mpc_settings']['horizon'] // 4} h horizon, perfect forecasts): "
                    f"{out['mpc_saving_fraction']:.1%} at {out['mpc_violation_ch_per_day']:.3f} "
                    f"°C·h/day, {out['mpc_seconds_per_decision'] * 1000:.0f} ms per decision "
                    f"(the agent against it: {out['saving_fraction_vs_mpc']:.1%})"
                ]
                if "mpc_saving_fraction" in out
                else []
            ),
            f"- comfort: agent {out['agent_violation_ch_per_day']:.3f} °C·h/day, limit "
            f"{limit:.3f} (max of the baseline's and the site's rule); worst day "
            f"{out.get('agent_worst_day', '')} at {out.get('agent_worst_day_violation_ch', 0.0):.3f}; "
            f"days over the limit: {len(over)}" + (f" ({', '.join(over)})" if over else ""),
            f"- inside the learned model: agent {gap['in_model']['agent']['electric_kwh']:.1f} kWh "
            f"electric at {gap['in_model']['agent']['comfort_violation_ch_per_day']:.3f} °C·h/day, "
            f"baseline {gap['in_model']['baseline']['electric_kwh']:.1f} kWh",
            f"- generalisation (days outside the training outdoor range "
            f"{out['generalisation']['train_outdoor_range_c']}): {out['generalisation']['status']}",
            f"- electricity: heating / COP {a['cop_heating']:g} + cooling / COP {a['cop_cooling']:g} "
            f"+ fan {a['fan_design_w']:g} W at {a['fan_design_m3s']:g} m³/s (cube law); cost at "
            f"the site's [tariff]",
            "",
            "| controller | electric kWh | cost | peak kW | violation °C·h/day | coil kWh (thermal) | fan kWh | fan h | CO₂ kg |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            *rows,
        ]
    )

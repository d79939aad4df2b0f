"""The paper's four-step guideline (its Figure 15) as a verdict a user can act on:
(1) accurate enough? (2) physically consistent? (3) if not, which prior to add (from the
rule-importance numbers of the prior-value study)? (4) does the agent generalise?"""

from __future__ import annotations

from typing import Any

PASS, FAIL, TODO, NA = "pass", "fail", "pending", "not needed"


def _best_rule(ri: list[dict[str, Any]], metric: str) -> tuple[str, float] | None:
    """The rule with the largest median RI on `metric` over the study's cells."""
    by_rule: dict[str, list[float]] = {}
    for row in ri:
        if row["metric"] == metric:
            by_rule.setdefault(str(row["rule"]), []).append(float(row["median"]))
    if not by_rule:
        return None
    rule, vals = max(by_rule.items(), key=lambda kv: sorted(kv[1])[len(kv[1]) // 2])
    return rule, sorted(vals)[len(vals) // 2]


def guideline(
    metrics: dict[str, Any],
    mae_threshold_c: float,
    study_ri: list[dict[str, Any]] | None,
    generalisation: dict[str, Any] | None = None,
) -> list[dict[str, str]]:
    accurate = metrics["mae_c"] <= mae_threshold_c
    consistent = metrics["trv_ch"] == 0 and metrics["wrong_sign_fraction"] == 0
    steps = [
        {
            "step": "1. accurate enough",
            "status": PASS if accurate else FAIL,
            "why": f"rolling 24 h MAE {metrics['mae_c']:.3f} °C against the site's gate {mae_threshold_c} °C",
        },
        {
            "step": "2. physically consistent",
            "status": PASS if consistent else FAIL,
            "why": f"TRV {metrics['trv_ch']:.4g} °C·h, wrong sign of dT/du in {metrics['wrong_sign_fraction']:.3%} "
            "of the Jacobian entries",
        },
    ]
    if accurate and consistent:
        steps.append({"step": "3. which prior to add", "status": NA, "why": "steps 1 and 2 pass"})
    elif not study_ri:
        steps.append(
            {
                "step": "3. which prior to add",
                "status": TODO,
                "why": "no prior-value study yet: materialise prior_value_study to rank the priors",
            }
        )
    else:
        metric = "trv_ch" if not consistent else "mae_c"
        best = _best_rule(study_ri, metric)
        why = (
            f"add the {best[0]} prior: largest median rule importance on {metric} ({best[1]:+.2f})"
            if best
            else f"the study has no rule importance on {metric}"
        )
        steps.append({"step": "3. which prior to add", "status": FAIL, "why": why})
    steps.append(_step_4(generalisation))
    return steps


def _step_4(gen: dict[str, Any] | None) -> dict[str, str]:
    """Does the agent keep comfort on days outside its training days' outdoor range?"""
    name = "4. agent generalises"
    if gen is None:
        # the consistency report is made before any agent: the step is decided downstream
        why = "decided in model_guideline, which reads the closed-loop evaluation of the agent"
        return {"step": name, "status": TODO, "why": why}
    days = gen.get("days_outside", [])
    lo, hi = gen.get("train_outdoor_range_c", [None, None])
    if not days:
        why = f"no evaluation day left the training range {lo}..{hi} degC outdoors: untested"
        return {"step": name, "status": TODO, "why": why}
    a, b = gen["agent"], gen["baseline"]
    why = (
        f"{len(days)} day(s) outside {lo}..{hi} degC: violation {a['comfort_violation_ch_per_day']:.3f} "
        f"vs baseline {b['comfort_violation_ch_per_day']:.3f} degC*h/day, electric saving {gen['saving_fraction']:.1%}"
    )
    return {"step": name, "status": PASS if gen["status"] == "pass" else FAIL, "why": why}


def guideline_markdown(steps: list[dict[str, str]]) -> str:
    rows = [f"| {s['step']} | {s['status'].upper()} | {s['why']} |" for s in steps]
    return "\n".join(
        [
            "## Guideline (paper Figure 15)",
            "",
            "| step | verdict | why |",
            "| --- | --- | --- |",
            *rows,
            "",
        ]
    )

"""One verdict, from one function, wherever a controller is judged: the Dagster metadata, the
MLflow version's description, the model card and the demo summary all print `verdict_table`,
so no page can say "every gate passed" beside numbers that say otherwise.

Each row is a figure, the bar it is held to, and whether it held; the figures that inform but
do not decide (coil and cost saving, the worst day, the days over the limit) are rows too, with
"—" as their bar. Units are in the labels, in one style: %, °C, °C·h/day, kWh.
"""

from __future__ import annotations

import math
from typing import Any

from pipeline.deploy.gate import Decision, GateResult


def _pct(v: float) -> str:
    return f"{v:.1%}" if math.isfinite(v) else "missing"


def _num(v: float, spec: str) -> str:
    return format(v, spec) if math.isfinite(v) else "missing"


def _f(d: dict[str, Any], key: str) -> float:
    try:
        return float(d[key])
    except (KeyError, TypeError, ValueError):
        return float("nan")


def _mark(ok: bool | None) -> str:
    return "—" if ok is None else ("pass" if ok else "**FAIL**")


def verdict_rows(
    results: list[GateResult], evaluation: dict[str, Any] | None = None
) -> list[tuple[str, str, str, str]]:
    """(figure, value, bar, pass/FAIL/—) for every gate that ran, in the gates' order."""
    rows: list[tuple[str, str, str, str]] = []
    for r in results:
        n = r.numbers
        if r.name == "consistency":
            mae, bar = n.get("mae_c", math.nan), n.get("mae_threshold_c", math.nan)
            trv, wrong = n.get("trv_ch", math.nan), n.get("wrong_sign_fraction", math.nan)
            rows += [
                ("zone model MAE [°C]", _num(mae, ".3f"), f"≤ {bar:.2f}", _mark(mae <= bar)),
                ("temperature response violation [°C·h]", _num(trv, ".3g"), "= 0", _mark(trv == 0)),
                ("wrong sign of dT/du", _pct(wrong), "= 0 %", _mark(wrong == 0)),
            ]
        elif r.name == "closed_loop":
            s, bar = n.get("saving_fraction", math.nan), n.get("min_saving", math.nan)
            v = n.get("agent_violation_ch_per_day", math.nan)
            lim = n.get("comfort_limit_ch_per_day", math.nan)
            rows += [
                (
                    "electric saving vs G36 with its economizer",
                    _pct(s),
                    f"≥ {bar:.1%}",
                    _mark(s >= bar),
                ),
                (
                    "comfort violation [°C·h/day], mean",
                    _num(v, ".3f"),
                    f"≤ {lim:.3f}",
                    _mark(v <= lim),
                ),
            ]
            ev = evaluation or {}
            if ev:
                over = ev.get("agent_days_over_limit") or []
                rows += [
                    (
                        "electricity [kWh], agent / baseline",
                        f"{_num(_f(ev, 'agent_electric_kwh'), '.1f')} / "
                        f"{_num(_f(ev, 'baseline_electric_kwh'), '.1f')}",
                        "—",
                        "—",
                    ),
                    ("coil energy saving", _pct(_f(ev, "coil_saving_fraction")), "—", "—"),
                    ("cost saving", _pct(_f(ev, "cost_saving_fraction")), "—", "—"),
                    (
                        "the rules alone: electric saving",
                        _pct(_f(ev, "prior_rules_saving_fraction")),
                        "—",
                        "—",
                    ),
                    (
                        f"worst day ({ev.get('agent_worst_day', '')}) [°C·h]",
                        _num(_f(ev, "agent_worst_day_violation_ch"), ".3f"),
                        "—",
                        "—",
                    ),
                    (
                        "days over the comfort limit",
                        f"{len(over)}" + (f" ({', '.join(over)})" if over else ""),
                        "—",
                        "—",
                    ),
                ]
        elif r.name == "bundle":
            d = n.get("onnx_max_abs_diff", math.nan)
            rows.append(
                ("ONNX vs torch, max abs difference", _num(d, ".1e"), "< 1e-05", _mark(d < 1e-5))
            )
            rows.append(
                ("checksums and shield", "; ".join(r.why) or "verified", "—", _mark(r.passed))
            )
    return rows


def gate_table(results: list[GateResult], evaluation: dict[str, Any] | None = None) -> str:
    """The gates' figures as a Markdown table (no decision: some gates may not have run)."""
    lines = ["| figure | value | bar | result |", "| --- | --- | --- | --- |"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in verdict_rows(results, evaluation)]
    return "\n".join(lines)


def verdict_table(
    results: list[GateResult], decision: Decision, evaluation: dict[str, Any] | None = None
) -> str:
    """The verdict as Markdown: the decision in one line, then the table of figures."""
    head = (
        "**production**: every gate passed"
        if decision.production
        else f"**candidate**, not production: {decision.summary}"
    )
    return head + "\n\n" + gate_table(results, evaluation)

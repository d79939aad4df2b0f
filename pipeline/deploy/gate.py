"""The registry gate as plain functions: each gate is a result with its numbers, and whether a
controller may become `production` is a function of those results alone (so an operator's
`registry promote` can re-check it from the version's tags)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from pipeline.consistency.gate import RULE_METRICS, consistency_failures

GATES = ("consistency", "closed_loop", "bundle")


@dataclass(frozen=True)
class GateResult:
    name: str
    passed: bool
    why: list[str] = field(default_factory=list)
    numbers: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def consistency_gate(report: dict[str, Any], mae_threshold_c: float) -> GateResult:
    why = consistency_failures(report, mae_threshold_c)
    nums = {k: _number(report, k) for k in RULE_METRICS}
    return GateResult("consistency", not why, why, nums | {"mae_threshold_c": mae_threshold_c})


def closed_loop_gate(
    evaluation: dict[str, Any], comfort_limit: float, min_saving: float
) -> GateResult:
    """The comfort rule and the headline saving (electric, against G36 with its economizer).
    A missing or non-finite figure fails: a gate that cannot read its number does not pass."""
    why = []
    violation = _number(evaluation, "agent_violation_ch_per_day")
    saving = _number(evaluation, "saving_fraction")
    if not math.isfinite(violation):
        why.append("no finite agent_violation_ch_per_day in the evaluation")
    elif violation > comfort_limit:
        why.append(f"violation {violation:.3f} > {comfort_limit:.3f} degC*h/day")
    if not math.isfinite(saving):
        why.append("no finite saving_fraction in the evaluation")
    elif saving < min_saving:
        why.append(
            f"electric saving against G36 with its economizer {saving:.1%} < {min_saving:.1%}"
        )
    nums = {
        "saving_fraction": saving,
        "agent_violation_ch_per_day": violation,
        "comfort_limit_ch_per_day": comfort_limit,
        "min_saving": min_saving,
    }
    return GateResult("closed_loop", not why, why, nums)


def _number(d: dict[str, Any], key: str) -> float:
    try:
        return float(d[key])
    except (KeyError, TypeError, ValueError):
        return float("nan")


def bundle_gate(checksum_ok: bool, onnx_max_abs_diff: float, shield_ok: bool) -> GateResult:
    why = []
    if not checksum_ok:
        why.append("checksums do not verify")
    if not onnx_max_abs_diff < 1e-5:
        why.append(f"ONNX differs from torch by {onnx_max_abs_diff:.2g} (must be < 1e-5)")
    if not shield_ok:
        why.append("the shield let an unsafe action through")
    return GateResult("bundle", not why, why, {"onnx_max_abs_diff": onnx_max_abs_diff})


@dataclass(frozen=True)
class Decision:
    production: bool
    failed: list[str]
    summary: str


def decide(results: list[GateResult]) -> Decision:
    """Production only when every gate ran and passed; a missing gate is a failed one."""
    by_name = {r.name: r for r in results}
    failed = [g for g in GATES if g not in by_name or not by_name[g].passed]
    if not failed:
        return Decision(True, [], "every gate passed")
    parts = [f"{g}: {'; '.join(by_name[g].why) if g in by_name else 'did not run'}" for g in failed]
    return Decision(False, failed, " | ".join(parts))


def as_tags(results: list[GateResult], decision: Decision) -> dict[str, str]:
    """What the version's tags record (and `registry promote` reads back)."""
    tags = {f"gate.{r.name}": "pass" if r.passed else "fail" for r in results}
    tags |= {f"gate.{r.name}.why": "; ".join(r.why) for r in results if r.why}
    tags["gate.decision"] = "production" if decision.production else "candidate"
    tags["gate.summary"] = decision.summary
    return tags


def results_from_tags(tags: dict[str, str]) -> list[GateResult]:
    return [
        GateResult(g, tags[f"gate.{g}"] == "pass", [w] if (w := tags.get(f"gate.{g}.why")) else [])
        for g in GATES
        if f"gate.{g}" in tags
    ]

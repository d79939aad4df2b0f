"""Rule importance (paper Eq 9): the value of each physical prior.

    RI_s(i) = log10(f(s) + eps) - log10(f(s ∪ {i}) + eps),   eps = 1e-6

f is a "lower is better" index (MAE, TRV); s the rule set of a baseline variant, i the rule
added. RI > 0: adding i lowered f (it helped); RI < 0: it hurt. One decade is RI = 1. eps
keeps f = 0 finite: a rule that takes TRV from 0.1 °C·h to exactly 0 scores
log10(0.1 + 1e-6) - log10(1e-6) = 5.0.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from pipeline.modnn.config import PRIORS, VARIANT_PRIORS

EPS = 1e-6

# the rules are the model's priors, and each variant's rule set is the one of modnn/config.py
RULES = PRIORS
VARIANT_RULES = VARIANT_PRIORS


@dataclass(frozen=True)
class RulePair:
    rule: str
    base: str  # variant with rule set s
    added: str  # variant with rule set s ∪ {rule}


def rule_pairs(variants: Iterable[str] = VARIANT_RULES) -> list[RulePair]:
    """Every (s, s ∪ {i}) pair the given variants allow, e.g. lstm -> modnn_lc is the structure."""
    vs = [v for v in VARIANT_RULES if v in set(variants)]
    by_rules = {VARIANT_RULES[v]: v for v in vs}
    pairs = []
    for base in vs:
        for rule in RULES:
            s = VARIANT_RULES[base]
            if rule not in s and (s | {rule}) in by_rules:
                pairs.append(RulePair(rule, base, by_rules[s | {rule}]))
    return pairs


def rule_importance(f_base: float, f_added: float, eps: float = EPS) -> float:
    """RI of adding a rule: f_base = f(s), f_added = f(s ∪ {i}); both must be >= 0."""
    if f_base < 0 or f_added < 0 or math.isnan(f_base) or math.isnan(f_added):
        raise ValueError(f"rule importance needs non-negative indices, got {f_base!r}, {f_added!r}")
    return math.log10(f_base + eps) - math.log10(f_added + eps)


def ri_table(
    runs: Iterable[Mapping[str, object]], metrics: Iterable[str] = ("mae_c", "trv_ch")
) -> list[dict[str, object]]:
    """RI for every rule pair, training size and metric, paired by seed.

    `runs` are dicts with at least variant, train_days, seed and the metric keys. Returns
    one row per (metric, rule, base, train_days) with the per-seed values, their median and
    spread (min, quartiles, max).
    """
    runs = list(runs)
    index = {(r["variant"], r["train_days"], r["seed"]): r for r in runs}
    variants = {str(r["variant"]) for r in runs}
    sizes = sorted({int(r["train_days"]) for r in runs})  # type: ignore[call-overload]
    rows: list[dict[str, object]] = []
    for metric in metrics:
        for pair in rule_pairs(variants):
            for days in sizes:
                values = []
                for (v, d, seed), run in index.items():
                    other = index.get((pair.added, d, seed))
                    if v == pair.base and d == days and other is not None:
                        values.append(rule_importance(float(run[metric]), float(other[metric])))  # type: ignore[arg-type]
                if not values:
                    continue
                q = np.quantile(values, [0.0, 0.25, 0.5, 0.75, 1.0])
                rows.append(
                    {
                        "metric": metric,
                        "rule": pair.rule,
                        "base": pair.base,
                        "added": pair.added,
                        "train_days": days,
                        "n": len(values),
                        "values": [round(v, 6) for v in values],
                        "median": float(q[2]),
                        "q25": float(q[1]),
                        "q75": float(q[3]),
                        "min": float(q[0]),
                        "max": float(q[4]),
                    }
                )
    return rows

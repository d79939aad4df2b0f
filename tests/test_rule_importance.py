"""Rule importance arithmetic (paper Eq 9) on hand-computed cases."""

from __future__ import annotations

import math

import pytest

from pipeline.study.rule_importance import (
    EPS,
    RulePair,
    ri_table,
    rule_importance,
    rule_pairs,
)


def test_ri_is_the_log10_ratio() -> None:
    # 1.0 -> 0.1: one decade better
    assert rule_importance(1.0, 0.1) == pytest.approx(math.log10(1 + EPS) - math.log10(0.1 + EPS))
    assert rule_importance(1.0, 0.1) == pytest.approx(1.0, abs=1e-5)
    # a rule that makes things worse is negative
    assert rule_importance(0.5, 0.7) == pytest.approx(math.log10(0.5 / 0.7), abs=1e-5)
    assert rule_importance(0.5, 0.7) < 0


def test_eps_keeps_zero_finite() -> None:
    # TRV 0.1 °C·h -> exactly 0: log10(0.1 + 1e-6) - log10(1e-6)
    assert rule_importance(0.1, 0.0) == pytest.approx(math.log10(0.100001) + 6.0)
    assert rule_importance(0.1, 0.0) == pytest.approx(5.0, abs=1e-4)
    assert rule_importance(0.0, 0.0) == 0.0
    assert rule_importance(0.0, 0.1) == pytest.approx(-5.0, abs=1e-4)


def test_negative_or_nan_indices_are_refused() -> None:
    with pytest.raises(ValueError):
        rule_importance(-0.1, 0.2)
    with pytest.raises(ValueError):
        rule_importance(float("nan"), 0.2)


def test_pairs_follow_the_variants_rule_sets() -> None:
    pairs = set(rule_pairs())
    assert pairs == {
        RulePair("structure", "lstm", "modnn_lc"),
        RulePair("constraint", "modnn_lc", "modnn_l"),
        RulePair("loss", "modnn_lc", "modnn_c"),
        RulePair("constraint", "modnn_c", "pimodnn"),
        RulePair("loss", "modnn_l", "pimodnn"),
    }
    # only the pairs the chosen variants allow
    assert set(rule_pairs(["lstm", "pimodnn"])) == set()
    assert set(rule_pairs(["modnn_c", "pimodnn"])) == {RulePair("constraint", "modnn_c", "pimodnn")}


def test_ri_table_pairs_runs_by_seed_and_size() -> None:
    runs = [
        {"variant": "modnn_c", "train_days": 7, "seed": 0, "mae_c": 1.0, "trv_ch": 0.1},
        {"variant": "pimodnn", "train_days": 7, "seed": 0, "mae_c": 0.1, "trv_ch": 0.0},
        {"variant": "modnn_c", "train_days": 7, "seed": 1, "mae_c": 0.5, "trv_ch": 0.0},
        {"variant": "pimodnn", "train_days": 7, "seed": 1, "mae_c": 0.5, "trv_ch": 0.0},
        {
            "variant": "modnn_c",
            "train_days": 14,
            "seed": 0,
            "mae_c": 0.4,
            "trv_ch": 1.0,
        },  # no partner
    ]
    rows = {(r["metric"], r["train_days"]): r for r in ri_table(runs)}
    assert set(rows) == {("mae_c", 7), ("trv_ch", 7)}
    mae = rows[("mae_c", 7)]
    assert mae["rule"] == "constraint" and mae["base"] == "modnn_c" and mae["n"] == 2
    assert sorted(mae["values"]) == pytest.approx([0.0, 1.0], abs=1e-5)
    assert mae["median"] == pytest.approx(0.5, abs=1e-5)
    trv = rows[("trv_ch", 7)]
    assert sorted(trv["values"]) == pytest.approx([0.0, 5.0], abs=1e-4)


def test_guideline_recommends_the_prior_with_the_largest_ri() -> None:
    from pipeline.consistency.guideline import guideline

    ri = [
        {"metric": "trv_ch", "rule": "constraint", "median": 5.0},
        {"metric": "trv_ch", "rule": "loss", "median": -0.3},
        {"metric": "mae_c", "rule": "loss", "median": 0.1},
    ]
    bad = {"mae_c": 0.3, "trv_ch": 2.0, "wrong_sign_fraction": 0.01}
    steps = {s["step"][:1]: s for s in guideline(bad, 0.5, ri)}
    assert steps["1"]["status"] == "pass" and steps["2"]["status"] == "fail"
    assert steps["3"]["status"] == "fail" and "constraint" in steps["3"]["why"]
    assert guideline(bad, 0.5, None)[2]["status"] == "pending"
    good = {"mae_c": 0.3, "trv_ch": 0.0, "wrong_sign_fraction": 0.0}
    assert [s["status"] for s in guideline(good, 0.5, ri)] == [
        "pass",
        "pass",
        "not needed",
        "pending",
    ]

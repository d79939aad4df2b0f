"""The registry gate on a real MLflow registry (SQLite): a failing gate moves `candidate` and
leaves `production` where it was; promote re-checks the gate; rollback restores the previous."""

from __future__ import annotations

import pytest

from pipeline.consistency.gate import consistency_failures
from pipeline.deploy import registry
from pipeline.deploy.gate import (
    GATES,
    GateResult,
    as_tags,
    bundle_gate,
    closed_loop_gate,
    consistency_gate,
    decide,
    results_from_tags,
)
from pipeline.tracking import configure_mlflow

REPORT = {"trv_ch": 0.0, "wrong_sign_fraction": 0.0, "mae_c": 0.31}
EVAL = {"saving_fraction": 0.24, "agent_violation_ch_per_day": 0.04}


def gates(mae_threshold_c: float) -> list[GateResult]:
    return [
        consistency_gate(REPORT, mae_threshold_c),
        closed_loop_gate(EVAL, comfort_limit=0.10, min_saving=0.0),
        bundle_gate(checksum_ok=True, onnx_max_abs_diff=2e-7, shield_ok=True),
    ]


def test_decision_is_a_function_of_the_gate_results() -> None:
    assert decide(gates(0.5)).production
    failed = decide(gates(0.0))  # an MAE threshold of 0 fails the consistency gate
    assert not failed.production and failed.failed == ["consistency"]
    assert "MAE 0.310 > 0.0" in failed.summary
    assert decide(gates(0.5)[:2]).failed == ["bundle"]  # a gate that did not run is a failure


@pytest.fixture
def mlflow(isolated_state):
    return configure_mlflow()


def _register(mlflow, name: str) -> str:
    with mlflow.start_run() as run:
        mlflow.log_param("x", 1)
    client = mlflow.MlflowClient()
    if not client.search_registered_models(filter_string=f"name = '{name}'"):
        client.create_registered_model(name)
    return str(
        client.create_model_version(name, f"runs:/{run.info.run_id}/x", run.info.run_id).version
    )


@pytest.mark.registry
def test_a_failing_gate_moves_candidate_and_leaves_production(mlflow) -> None:
    name = "test-site-controller"
    v1 = _register(mlflow, name)
    assert registry.gate_version(mlflow, name, v1, gates(0.5)).production
    assert registry.aliases(mlflow, name) == {"candidate": v1, "production": v1}
    v2 = _register(mlflow, name)
    decision = registry.gate_version(mlflow, name, v2, gates(0.0))
    assert not decision.production
    assert registry.aliases(mlflow, name) == {"candidate": v2, "production": v1}
    tags = mlflow.MlflowClient().get_model_version(name, v2).tags
    assert tags["gate.consistency"] == "fail" and tags["gate.decision"] == "candidate"
    with pytest.raises(registry.RegistryError, match="the gate failed"):
        registry.promote(mlflow, name, v2)  # promote re-checks the recorded gate
    assert registry.aliases(mlflow, name)["production"] == v1


@pytest.mark.registry
def test_rollback_returns_to_the_previous_production(mlflow) -> None:
    name = "test-site-controller"
    v1 = _register(mlflow, name)
    registry.gate_version(mlflow, name, v1, gates(0.5))
    v2 = _register(mlflow, name)
    registry.gate_version(mlflow, name, v2, gates(0.5))
    assert registry.aliases(mlflow, name)["production"] == v2
    out = registry.rollback(mlflow, name)
    assert out == {"model": name, "production": v1, "previous": v2}
    assert registry.promote(mlflow, name, v2)["production"] == v2  # its gate passed: allowed


@pytest.mark.registry
def test_cli_registry_refuses_a_failed_version_in_one_line(mlflow, capsys) -> None:
    from pipeline.cli import main

    name = "test-site-controller"
    v1 = _register(mlflow, name)
    registry.gate_version(mlflow, name, v1, gates(0.0))
    rc = main(["registry", "promote", "--model", name, "--version", v1])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "the gate failed" in err[0]


# --- the closed-loop gate on each failing branch -----------------------------------------


@pytest.mark.parametrize(
    ("evaluation", "why"),
    [
        ({"saving_fraction": 0.04, "agent_violation_ch_per_day": 0.02}, "4.0% < 5.0%"),
        ({"saving_fraction": -0.12, "agent_violation_ch_per_day": 0.0}, "-12.0% < 5.0%"),
        ({"saving_fraction": 0.30, "agent_violation_ch_per_day": 0.11}, "violation 0.110 > 0.100"),
        ({"saving_fraction": float("nan"), "agent_violation_ch_per_day": 0.0}, "no finite saving"),
        ({"agent_violation_ch_per_day": 0.0}, "no finite saving"),
        ({"saving_fraction": 0.3, "agent_violation_ch_per_day": float("nan")}, "no finite agent"),
        ({"saving_fraction": 0.3}, "no finite agent"),
        ({"saving_fraction": None, "agent_violation_ch_per_day": 0.0}, "no finite saving"),
    ],
)
def test_the_closed_loop_gate_fails_each_way_it_should(evaluation, why) -> None:
    result = closed_loop_gate(evaluation, comfort_limit=0.10, min_saving=0.05)
    assert not result.passed and any(why in w for w in result.why), result.why


def test_the_closed_loop_gate_passes_at_its_bars_exactly() -> None:
    """At the saving bar and the comfort limit themselves the gate passes (>= and <=)."""
    ok = closed_loop_gate(
        {"saving_fraction": 0.05, "agent_violation_ch_per_day": 0.10},
        comfort_limit=0.10,
        min_saving=0.05,
    )
    assert ok.passed and ok.why == []


@pytest.mark.registry
def test_an_agent_worse_than_the_baseline_stays_a_candidate_with_the_reason(mlflow) -> None:
    """The demo's old failure: 12 % more electricity than G36 with its economizer, comfort
    held. The version is registered, gets `candidate`, not `production`, and its tags say why."""
    name = "worse-site-controller"
    worse = {"saving_fraction": -0.12, "agent_violation_ch_per_day": 0.031}
    results = [
        consistency_gate(REPORT, 0.5),
        closed_loop_gate(worse, comfort_limit=0.10, min_saving=0.05),
        bundle_gate(checksum_ok=True, onnx_max_abs_diff=2e-7, shield_ok=True),
    ]
    v1 = _register(mlflow, name)
    decision = registry.gate_version(mlflow, name, v1, results)
    assert not decision.production and decision.failed == ["closed_loop"]
    assert registry.aliases(mlflow, name) == {"candidate": v1, "production": None}
    tags = dict(mlflow.MlflowClient().get_model_version(name, v1).tags)
    assert tags["gate.decision"] == "candidate" and tags["gate.closed_loop"] == "fail"
    assert (
        "electric saving against G36 with its economizer -12.0% < 5.0%"
        in tags["gate.closed_loop.why"]
    )
    with pytest.raises(registry.RegistryError, match="the gate failed"):
        registry.promote(mlflow, name, v1)


# --- the consistency and bundle gates on each failing branch ------------------------------


@pytest.mark.parametrize(
    ("report", "why"),
    [
        ({}, ["no finite trv_ch", "no finite wrong_sign_fraction", "no finite mae_c"]),
        (REPORT | {"mae_c": float("nan")}, ["no finite mae_c in the report"]),
        (REPORT | {"mae_c": None}, ["no finite mae_c in the report"]),
        (REPORT | {"mae_c": "0.2"}, ["no finite mae_c in the report"]),
        (REPORT | {"trv_ch": float("inf")}, ["no finite trv_ch in the report"]),
        (REPORT | {"wrong_sign_fraction": True}, ["no finite wrong_sign_fraction"]),
        (REPORT | {"trv_ch": 0.004}, ["TRV 0.004 degC*h (must be 0)"]),
        (REPORT | {"trv_ch": -0.5}, ["TRV -0.5 degC*h (must be 0)"]),
        (REPORT | {"wrong_sign_fraction": 0.0125}, ["wrong sign of dT/du in 1.25%"]),
        (REPORT | {"mae_c": 0.5001}, ["MAE 0.500 > 0.5 degC"]),
    ],
)
def test_the_consistency_rule_fails_each_way_it_should(report, why) -> None:
    got = consistency_failures(report, 0.5)
    assert len(got) == len(why) and all(w in g for w, g in zip(why, got, strict=True)), got
    result = consistency_gate(report, 0.5)
    assert not result.passed and result.why == got
    assert result.numbers["mae_threshold_c"] == 0.5


def test_the_consistency_rule_passes_at_its_bar_and_records_the_numbers() -> None:
    assert consistency_failures(REPORT | {"mae_c": 0.5}, 0.5) == []
    ok = consistency_gate(REPORT, 0.5)
    assert ok.passed and ok.numbers == {
        "trv_ch": 0.0,
        "wrong_sign_fraction": 0.0,
        "mae_c": 0.31,
        "mae_threshold_c": 0.5,
    }


@pytest.mark.parametrize(
    ("args", "why"),
    [
        ((False, 2e-7, True), ["checksums do not verify"]),
        ((True, 1e-5, True), ["ONNX differs from torch by 1e-05 (must be < 1e-5)"]),
        ((True, float("nan"), True), ["ONNX differs from torch by nan (must be < 1e-5)"]),
        ((True, 2e-7, False), ["the shield let an unsafe action through"]),
        (
            (False, 3e-3, False),
            [
                "checksums do not verify",
                "ONNX differs from torch by 0.003 (must be < 1e-5)",
                "the shield let an unsafe action through",
            ],
        ),
    ],
)
def test_the_bundle_gate_fails_each_way_it_should(args, why) -> None:
    result = bundle_gate(*args)
    assert not result.passed and result.why == why
    assert bundle_gate(True, 9.9e-6, True).passed


def test_the_closed_loop_gate_records_what_decided_it() -> None:
    r = closed_loop_gate(EVAL, comfort_limit=0.1, min_saving=0.05)
    assert r.passed and r.numbers == {
        "saving_fraction": 0.24,
        "agent_violation_ch_per_day": 0.04,
        "comfort_limit_ch_per_day": 0.1,
        "min_saving": 0.05,
    }
    worse = closed_loop_gate(
        {"saving_fraction": 0.01, "agent_violation_ch_per_day": 0.3}, 0.1, 0.05
    )
    assert worse.why == [
        "violation 0.300 > 0.100 degC*h/day",
        "electric saving against G36 with its economizer 1.0% < 5.0%",
    ]


def test_tags_record_the_decision_and_read_back_the_same() -> None:
    results = gates(0.0)  # consistency fails, the others pass
    decision = decide(results)
    tags = as_tags(results, decision)
    assert tags == {
        "gate.consistency": "fail",
        "gate.closed_loop": "pass",
        "gate.bundle": "pass",
        "gate.consistency.why": "MAE 0.310 > 0.0 degC",
        "gate.decision": "candidate",
        "gate.summary": "consistency: MAE 0.310 > 0.0 degC",
    }
    back = results_from_tags(tags)
    assert [(r.name, r.passed) for r in back] == [
        ("consistency", False),
        ("closed_loop", True),
        ("bundle", True),
    ]
    assert decide(back).failed == ["consistency"] and back[0].why == ["MAE 0.310 > 0.0 degC"]
    assert results_from_tags({"gate.bundle": "pass"})[0].name == "bundle"
    assert decide(results_from_tags({})).failed == list(GATES)
    passing = as_tags(gates(0.5), decide(gates(0.5)))
    assert passing["gate.decision"] == "production" and "gate.consistency.why" not in passing
    assert decide(results_from_tags(passing)).production


def test_several_failed_gates_are_all_named_in_order() -> None:
    results = [
        consistency_gate(REPORT, 0.0),
        closed_loop_gate({"saving_fraction": -0.1, "agent_violation_ch_per_day": 0.0}, 0.1, 0.05),
    ]
    d = decide(results)
    assert not d.production and d.failed == ["consistency", "closed_loop", "bundle"]
    assert d.summary == (
        "consistency: MAE 0.310 > 0.0 degC | closed_loop: electric saving against G36 with its "
        "economizer -10.0% < 5.0% | bundle: did not run"
    )


def test_the_gates_words_and_numbers_are_exact() -> None:
    """What the tags, the summary and `registry promote` show, to the character."""
    both = GateResult("closed_loop", False, ["a", "b"])
    d = decide([consistency_gate(REPORT, 0.5), both, bundle_gate(True, 2e-7, True)])
    assert d.production is False and d.failed == ["closed_loop"]
    assert d.summary == "closed_loop: a; b"
    tags = as_tags([both], d)
    assert tags["gate.closed_loop.why"] == "a; b"
    ok = decide(gates(0.5))
    assert ok.production is True and ok.failed == [] and ok.summary == "every gate passed"
    assert bundle_gate(True, 2e-7, True).numbers == {"onnx_max_abs_diff": 2e-7}
    assert closed_loop_gate({}, 0.1, 0.05).why == [
        "no finite agent_violation_ch_per_day in the evaluation",
        "no finite saving_fraction in the evaluation",
    ]
    passing = results_from_tags({"gate.bundle": "pass"})
    assert passing == [GateResult("bundle", True, [])]
    assert GateResult("bundle", True, [], {"x": 1.0}).to_dict() == {
        "name": "bundle",
        "passed": True,
        "why": [],
        "numbers": {"x": 1.0},
    }


# --- one verdict: the table every page prints ----------------------------------------------


def test_the_verdict_table_shows_each_figure_its_bar_and_the_decision(mlflow) -> None:
    """The worse-than-baseline agent: the table's head says candidate with the reason, the
    saving row is FAIL with its number and bar, comfort passes with its worst day beside it,
    and the MLflow version's description is that same table."""
    from pipeline.deploy.verdict import verdict_rows, verdict_table

    worse = {
        "saving_fraction": -0.12,
        "agent_violation_ch_per_day": 0.031,
        "agent_electric_kwh": 97.9,
        "baseline_electric_kwh": 87.4,
        "coil_saving_fraction": 0.215,
        "cost_saving_fraction": -0.08,
        "prior_rules_saving_fraction": 0.088,
        "agent_worst_day": "2025-08-08",
        "agent_worst_day_violation_ch": 0.25,
        "agent_days_over_limit": ["2025-08-08"],
    }
    results = [
        consistency_gate(REPORT, 0.5),
        closed_loop_gate(worse, comfort_limit=0.10, min_saving=0.05),
        bundle_gate(checksum_ok=True, onnx_max_abs_diff=2e-7, shield_ok=True),
    ]
    rows = {r[0]: r[1:] for r in verdict_rows(results, worse)}
    assert rows["electric saving vs G36 with its economizer"] == ("-12.0%", "≥ 5.0%", "**FAIL**")
    assert rows["comfort violation [°C·h/day], mean"] == ("0.031", "≤ 0.100", "pass")
    assert rows["electricity [kWh], agent / baseline"] == ("97.9 / 87.4", "—", "—")
    assert rows["worst day (2025-08-08) [°C·h]"] == ("0.250", "—", "—")
    assert rows["days over the comfort limit"] == ("1 (2025-08-08)", "—", "—")
    assert rows["ONNX vs torch, max abs difference"] == ("2.0e-07", "< 1e-05", "pass")
    assert rows["zone model MAE [°C]"][2] == "pass"
    decision = decide(results)
    table = verdict_table(results, decision, worse)
    assert table.startswith("**candidate**, not production: closed_loop: electric saving")
    name = "verdict-site-controller"
    v1 = _register(mlflow, name)
    registry.gate_version(mlflow, name, v1, results, description=table)
    assert mlflow.MlflowClient().get_model_version(name, v1).description == table
    # a missing figure reads "missing" and fails, as the gate does
    nan_gate = closed_loop_gate({}, comfort_limit=0.10, min_saving=0.05)
    rows = {r[0]: r[1:] for r in verdict_rows([nan_gate])}
    assert rows["electric saving vs G36 with its economizer"] == ("missing", "≥ 5.0%", "**FAIL**")
    passing = [r for r in results if r.name != "closed_loop"] + [
        closed_loop_gate(worse | {"saving_fraction": 0.104}, 0.10, 0.05)
    ]
    assert verdict_table(passing, decide(passing)).startswith("**production**: every gate passed")


def test_a_run_logged_after_the_work_spans_the_work(mlflow) -> None:
    """The agent and the study are logged once done: their runs must still last as long as
    the work (MLflow showed 7 s for 17 min of training), and a member's run nests under the
    ensemble's."""
    from pipeline.tracking import run_spanning

    with (
        run_spanning(mlflow, "thermopilot", "parent", 1029.0) as parent,
        run_spanning(mlflow, "thermopilot", "child", 30.0, nested=True) as child,
    ):
        pass
    client = mlflow.MlflowClient()
    p, c = client.get_run(parent.info.run_id), client.get_run(child.info.run_id)
    assert 1029_000 <= p.info.end_time - p.info.start_time < 1029_000 + 60_000
    assert 30_000 <= c.info.end_time - c.info.start_time < 30_000 + 60_000
    assert c.data.tags["mlflow.parentRunId"] == p.info.run_id
    assert p.info.status == c.info.status == "FINISHED"

"""The registry gate on a real MLflow registry (SQLite): a failing gate moves `candidate` and
leaves `production` where it was; promote re-checks the gate; rollback restores the previous."""

from __future__ import annotations

import pytest

from pipeline.deploy import registry
from pipeline.deploy.gate import GateResult, bundle_gate, closed_loop_gate, consistency_gate, decide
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

"""What an operator reads, in a real browser: `dagster-webserver` and `mlflow ui` on free
loopback ports over a small materialised state, Debian's headless Chromium on their pages.

The pages must show the verdict (its words and its table), the plots (as images), the
schedule's own description and no missing partition, and the MLflow controller version its
verdict as description and its signature. `THERMOPILOT_SCREENSHOTS=DIR` keeps a screenshot of
every page looked at (docs/screenshots/take_ui.sh does so after `make demo`)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.cli.fleet import PROFILES
from pipeline.paths import PROJECT_ROOT
from tests import browser

SITE = "virtual-office"
RUN_CONFIG = {
    "virtual_site_trends": {"config": {"days": 16, "start": "2025-06-24"}},
    "regime_windows": {"config": {"train_days": 5, "val_days": 2, "test_days": 2}},
    "pimodnn_tuning": {"config": {"trials": 2, "epochs": 3}},
    "pimodnn_model": {"config": {"epochs": 3}},
    **{
        k: PROFILES["smoke"][k]
        for k in ("pimodnn_ensemble", "sac_agent", "controller_evaluation", "deployable_controller")
    },
}
MATERIALISE = """
import json, sys
from pipeline.cli.state_runs import materialize
config = json.loads(sys.argv[1])
materialize("deployable_controller", config)
materialize("model_residuals", {})
"""


def look(dagster: str, mlflow: str, shots: Path | None) -> dict[str, str]:
    """Open each page an operator reads and assert on what it renders; the texts, by page."""
    seen: dict[str, str] = {}
    with browser.chromium() as page:

        def visit(name: str, url: str, *wanted: str) -> str:
            page.open(url)
            text = page.wait_text(*wanted, seconds=90)
            if shots is not None:
                page.screenshot(shots / f"ui_{name}.png")
            seen[name] = text
            return text

        # Dagster renders Markdown metadata in the table itself: the verdict is read as text
        asset = f"{dagster}/assets/{{}}?partition={SITE}"
        text = visit(
            "deployable_controller",
            asset.format("deployable_controller"),
            "verdict",
            "electric saving vs G36 with its economizer",
            "ONNX vs torch, max abs difference",
        )
        assert "production: every gate passed" in text or "candidate, not production" in text
        visit(
            "controller_evaluation",
            asset.format("controller_evaluation"),
            "closed-loop gate",
            "comfort violation [°C·h/day], mean",
        )
        # the evaluation's report (behind its link): the daily electricity plot must render
        assert page.scroll_to("verdict")
        if shots is not None:
            page.screenshot(shots / "ui_controller_evaluation_verdict.png")
        page.click_text("[Show Markdown]")  # a large report is behind a link, a small one inline
        assert page.wait_images() >= 1, "controller_evaluation: its plot did not render"
        if shots is not None:
            time.sleep(1.5)  # the dialog fades in: photograph it opaque
            page.screenshot(shots / "ui_controller_evaluation_plot.png")
        visit("model_residuals", asset.format("model_residuals"), "drift_rule", "[Show Markdown]")
        # a Markdown value with an image sits behind a link: open it, the plot must render
        assert page.click_text("[Show Markdown]") >= 1
        assert page.wait_images() >= 1, "model_residuals: its plot did not render"
        if shots is not None:
            time.sleep(1.5)  # the dialog fades in: photograph it opaque
            page.screenshot(shots / "ui_model_residuals_plot.png")
        # not "Every hour": the hours where Monday 03:00 falls in some zone
        visit("automation", f"{dagster}/automation", "weekly_retrain", "only on Monday")
        # the schedule's own page: its description says when it really runs
        visit(
            "weekly_retrain",
            f"{dagster}/locations/__repository__@thermopilot/schedules/weekly_retrain",
            "Monday 03:00 in each site's time zone",
        )
        # the demo's site only: no partition of a site the demo never ran shows as missing
        visit(
            "partitions",
            f"{dagster}/assets/deployable_controller?view=partitions",
            "Materialized (1)",
            "Missing (0)",
        )
        version = visit(
            "mlflow_controller_version",
            f"{mlflow}/#/models/{SITE}-controller/versions/1",
            "electric saving vs G36 with its economizer",
        )
        assert "every gate passed" in version or "candidate, not production" in version
        # the signature: MLflow lists its inputs and outputs folded; unfold both
        page.wait_text("Inputs (5)", "Outputs (5)")
        assert page.click_text("Inputs (5)") and page.click_text("Outputs (5)")
        seen["mlflow_schema"] = page.wait_text("zone_temp", "timestamp", "decided_by")
        if shots is not None:
            page.screenshot(shots / "ui_mlflow_controller_schema.png")
    return seen


@pytest.mark.slow
def test_the_pages_an_operator_reads_tell_the_truth(tmp_path: Path) -> None:
    if shutil.which("chromium") is None:  # under CI=true the conftest refuses to start instead
        pytest.skip("chromium not installed (Debian package chromium; .ci/run installs it)")
    state = tmp_path / "state"
    home = state / "dagster_home"
    home.mkdir(parents=True)
    (home / "dagster.yaml").write_text((PROJECT_ROOT / "config" / "dagster.yaml").read_text())
    site = tmp_path / "virtual_office.toml"  # the demo's site, with gates a small run passes
    text = (PROJECT_ROOT / "sites" / "virtual_office.toml").read_text()
    text = text.replace("[control]\n", "[control]\nmax_violation_ch_per_day = 1000.0\n", 1)
    site.write_text(text + "\n[model]\nmae_threshold_c = 5.0\n")
    env = {
        k: v for k, v in os.environ.items() if not k.startswith(("THERMOPILOT_", "DAGSTER_"))
    } | {
        "THERMOPILOT_STATE": str(state),
        "DAGSTER_HOME": str(home),
        "THERMOPILOT_SITE": str(site),
    }
    made = subprocess.run(
        [sys.executable, "-c", MATERIALISE, json.dumps(RUN_CONFIG)],
        cwd=PROJECT_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert made.returncode == 0, made.stderr[-4000:]
    shots = (
        Path(os.environ["THERMOPILOT_SCREENSHOTS"])
        if "THERMOPILOT_SCREENSHOTS" in os.environ
        else None
    )
    with browser.ui_servers(state, env, tmp_path) as (dagster, mlflow):
        look(dagster, mlflow, shots)

"""Screenshots of the pages an operator reads, after `make demo`, by the browser test's own
walk (tests/test_browser_ui.py `look`): the verdict of deployable_controller and
controller_evaluation, the residuals plot, the Automation page, the partitions and the MLflow
controller version with its signature.

usage: .venv/bin/python docs/screenshots/take_ui.py [STATE_DIR] [OUT_DIR]
       (default state/ and docs/screenshots/; needs Debian's chromium)
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests import browser  # noqa: E402
from tests.test_browser_ui import look  # noqa: E402


def main() -> int:
    state = Path(sys.argv[1] if len(sys.argv) > 1 else ROOT / "state").resolve()
    out = Path(sys.argv[2] if len(sys.argv) > 2 else ROOT / "docs" / "screenshots").resolve()
    env = dict(os.environ) | {
        "THERMOPILOT_STATE": str(state),
        "DAGSTER_HOME": str(state / "dagster_home"),
    }
    with browser.ui_servers(state, env, Path("/tmp")) as (dagster, mlflow):
        look(dagster, mlflow, out)
        with browser.chromium() as page:  # the whole catalog: does any asset show "missing"?
            page.open(f"{dagster}/assets")
            text = page.wait_text("deployable_controller", seconds=90)
            page.screenshot(out / "ui_catalog.png")
            missing = [line for line in text.splitlines() if "missing" in line.lower()]
            print(f"catalog: {len(missing)} line(s) saying missing: {missing}")
    print(f"screenshots in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Shared fixtures: every test gets its own state folder (warehouse, parquet, MLflow), and the
whole run must leave the working tree as it found it (nothing a run produces lands in git)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import settings

from pipeline import paths

# property tests draw the same examples on every run and machine (a run that fails elsewhere
# fails here too); HYPOTHESIS_PROFILE=explore draws new ones, to look for more
settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

LINK_CSV = paths.shared_data_dir() / "link_office_2021" / "link_office_2021.csv"
SITES = paths.PROJECT_ROOT / "sites"
# what a test run may add beside the sources: caches of the tools themselves
_TOOL_CACHES = ("__pycache__", ".pytest_cache", ".hypothesis", ".mypy_cache", ".ruff_cache")
_BEFORE = pytest.StashKey[set[str] | None]()


@pytest.fixture(autouse=True)
def isolated_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    state = tmp_path / "state"
    (state / "mlflow").mkdir(parents=True)
    monkeypatch.setenv("THERMOPILOT_STATE", str(state))
    monkeypatch.delenv("THERMOPILOT_DUCKDB", raising=False)
    # MLflow points at this test's state too, so no stray call can write ./mlruns
    uri = f"sqlite:///{state / 'mlflow' / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    if "mlflow" in sys.modules:  # mlflow keeps the last URI in-process: reset it as well
        sys.modules["mlflow"].set_tracking_uri(uri)
        sys.modules["mlflow"].set_registry_uri(uri)
    return state


@pytest.fixture
def link_csv() -> Path:
    if not LINK_CSV.exists():
        pytest.skip(
            f"real data not present at {LINK_CSV} (it lives in ../shared/data beside the project)"
        )
    return LINK_CSV


def _tree_status() -> set[str] | None:
    """git status with ignored files too (an ignored mlruns/ is still a leak); None outside git
    and in mutmut's copy under mutants/ (its runs would race the checkout's index lock)."""
    if "MUTANT_UNDER_TEST" in os.environ:
        return None
    try:
        out = subprocess.run(
            ["git", "status", "--porcelain", "--ignored"],
            cwd=paths.PROJECT_ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    entries = {line[3:] for line in out.splitlines()}
    return {e for e in entries if not any(c in Path(e).parts for c in _TOOL_CACHES)}


# Under CI=true a promise is never skipped: what the tests need must be there (one line
# naming what is missing, before any test runs), and a test that skips anyway fails.
# Locally skips stay allowed; `-ra` lists them at the end of the run.
ON_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def ci_missing() -> list[str]:
    """What a CI run needs and this machine lacks."""
    import shutil

    from pipeline.services.postgres import PgUnavailable, find_pg_bin

    missing = []
    if shutil.which("redis-server") is None:
        missing.append("redis-server (Debian package redis-server)")
    if shutil.which("chromium") is None:
        missing.append("chromium for the browser test (Debian package chromium)")
    try:
        find_pg_bin()
    except PgUnavailable:
        missing.append("PostgreSQL's initdb/pg_ctl/postgres (Debian package postgresql)")
    if not (os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")):
        missing.append("a C compiler (cc or gcc) for the compiled step loop")
    if not LINK_CSV.exists():
        missing.append(f"the real office data at {LINK_CSV}")
    if os.environ.get("THERMOPILOT_ROLLOUT") == "torch":
        missing.append("the compiled step loop (THERMOPILOT_ROLLOUT=torch is set)")
    return missing


def pytest_configure(config: pytest.Config) -> None:
    if ON_CI and (missing := ci_missing()):
        raise pytest.UsageError(f"CI=true and this machine lacks: {'; '.join(missing)}")


def pytest_sessionstart(session: pytest.Session) -> None:
    session.config.stash[_BEFORE] = _tree_status()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):
    report = yield
    if ON_CI and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"skipped under CI=true, where nothing may skip: {reason}"
    return report


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """The test that a full run leaves `git status` clean: it fails the session otherwise."""
    before, after = session.config.stash.get(_BEFORE, None), _tree_status()
    if before is None or after is None:
        return
    new = sorted(after - before)
    if new:
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        msg = f"the test run left files in the working tree: {', '.join(new)}"
        if reporter is not None:
            reporter.write_line(f"FAILED working tree check: {msg}", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED

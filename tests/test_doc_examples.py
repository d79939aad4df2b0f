"""Every command example in the README and the docs runs as written.

Examples are the `thermopilot` lines of ```bash blocks (```text blocks are synopses) and the
```python blocks of the operator's guide. Each command line must parse with the real parser;
those that need nothing a demo makes (ingest, fit on the real data) run for real, and the `act`
examples run against a bundle made here at the path they name: a fresh observation must be
decided by the policy (the README's example once answered "fallback: timestamp stale").
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import paths
from pipeline.cli import build_parser

ROOT = paths.PROJECT_ROOT
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
BLOCK = re.compile(r"```(bash|python)\n(.*?)```", re.S)
# a command that needs the demo's state, or minutes of work: parsed, not run
PARSE_ONLY = ("registry", "demo", "fleet", "study", "train-agent", "evaluate-controller", "site")


def examples(kind: str) -> list[tuple[str, str]]:
    """(page, text) of every example of `kind`: a command line, or a python block."""
    out = []
    for page in PAGES:
        for lang, body in BLOCK.findall(page.read_text(encoding="utf-8")):
            if lang != kind:
                continue
            if kind == "python":
                out.append((page.name, body))
                continue
            for line in body.replace("\\\n", " ").splitlines():
                line = line.split("  #")[0].strip()
                if re.match(r"^(\.venv/bin/)?thermopilot\s", line):
                    out.append((page.name, line))
    return out


COMMANDS = examples("bash")


def test_the_docs_have_command_examples() -> None:
    pages = {p for p, _ in COMMANDS}
    assert {"README.md", "own-building.md", "operators.md"} <= pages


@pytest.mark.parametrize(
    ("page", "line"), COMMANDS, ids=[f"{p}:{i}" for i, (p, _) in enumerate(COMMANDS)]
)
def test_every_command_example_parses(page: str, line: str) -> None:
    argv = shlex.split(line)[1:]
    try:
        build_parser(argv[0]).parse_args(argv)
    except SystemExit as e:
        pytest.fail(f"{page}: `{line}` does not parse (exit {e.code})")


@pytest.fixture
def workdir(tmp_path: Path) -> Path:
    """A folder laid out like the repository root (sites/, .venv/, ../shared), so the examples'
    relative paths resolve while what they write stays in the test's folder."""
    work = tmp_path / "repo"
    work.mkdir()
    for name in ("sites", ".venv"):
        (work / name).symlink_to(ROOT / name)
    (tmp_path / "shared").symlink_to(paths.shared_data_dir().parent)
    return work


def _bundle_at(where: Path) -> None:
    from tests.control_fixtures import small_bundle

    small_bundle(where)


def _run(line: str, cwd: Path, state: Path) -> subprocess.CompletedProcess[str]:
    """The line as written, by bash, in `cwd` (`thermopilot` on PATH: the venv's)."""
    venv_bin = str(Path(sys.executable).parent)
    env = os.environ | {
        "THERMOPILOT_STATE": str(state),
        "PATH": venv_bin + os.pathsep + os.environ.get("PATH", ""),
    }
    return subprocess.run(
        ["bash", "-c", line], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )


@pytest.mark.slow
def test_runnable_command_examples_run(workdir: Path, isolated_state: Path, link_csv: Path) -> None:
    bundle_needed = any(shlex.split(line)[1] == "act" for _, line in COMMANDS)
    if bundle_needed:
        _bundle_at(workdir / "state" / "deploy" / "virtual-office" / "current")
    ran = []
    for page, line in COMMANDS:
        command = shlex.split(line)[1]
        if command in PARSE_ONLY:
            continue
        (workdir / "state" / "out").mkdir(parents=True, exist_ok=True)
        done = _run(line, workdir, isolated_state)
        assert done.returncode == 0, (
            f"{page}: `{line}` exit {done.returncode}: {done.stderr[-2000:]}"
        )
        if command == "act":
            decision = json.loads(done.stdout)
            assert decision["decided_by"] == "policy", f"{page}: `{line}` -> {decision['reasons']}"
        ran.append(command)
    assert {"ingest", "fit", "act"} <= set(ran)


def test_python_examples_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocks = [(p, b) for p, b in examples("python") if "load_controller" in b]
    assert blocks, "the operator's guide shows load_controller"
    _bundle_at(tmp_path / "current")
    monkeypatch.chdir(tmp_path)
    for page, body in blocks:
        scope: dict[str, object] = {}
        exec(compile(body, page, "exec"), scope)  # noqa: S102 - our own docs
        decision = scope["decision"]
        assert isinstance(decision, dict) and decision["decided_by"] == "policy", (page, decision)


def test_the_reward_weights_the_docs_state_are_the_codes() -> None:
    """docs/control.md states the default reward's r3 and r1 and its energy basis; they must
    be the values `control/reward.py` trains with (the README once said otherwise)."""
    from pipeline.control.reward import DEFAULT, PAPER

    text = (ROOT / "docs" / "control.md").read_text().replace("−", "-")
    r3 = re.search(r"r3 is (-?[\d.e-]+) per electric kW", text)
    r1 = re.search(r"r1 \(comfort\) is (-?[\d.]+) per °F", text)
    assert r3 and r1, "docs/control.md no longer states r3 and r1"
    assert float(r3.group(1)) == DEFAULT.energy and float(r1.group(1)) == DEFAULT.comfort
    assert DEFAULT.energy_basis == "electric" and PAPER.energy_basis != "electric"

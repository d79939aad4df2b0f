"""The house rules of DESIGN.md's layout, checked from the import graph (AST) of every module.

Every `import x`, `from x import y` (relative ones resolved), and `importlib.import_module("x")`
or `__import__("x")` with a literal name counts, at module level or inside a function: a lazy
import is still an import of that package.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from pipeline.paths import PROJECT_ROOT

PACKAGE = PROJECT_ROOT / "pipeline"


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, root: Path) -> set[str]:
    """Absolute names of every module `path` imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{a.name}" for a in node.names)  # `from pipeline import defs`
        elif isinstance(node, ast.Call) and node.args:
            fn = node.func
            name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            arg = node.args[0]
            if name in ("import_module", "__import__") and isinstance(arg, ast.Constant):
                found.add(str(arg.value))
    return found


def _hits(imported: set[str], banned: tuple[str, ...], allowed: tuple[str, ...] = ()) -> list[str]:
    def hit(m: str, b: str) -> bool:
        return m == b or m.startswith(b + ".") or (b == "dagster" and m.startswith("dagster_"))

    ok = {m for m in imported for a in allowed if hit(m, a)}
    return sorted({m for m in imported for b in banned if hit(m, b)} - ok)


@dataclass(frozen=True)
class Rule:
    """Modules under `where` (package paths relative to pipeline/) never import `banned`;
    `except_modules` are the named exceptions."""

    name: str
    where: tuple[str, ...]
    banned: tuple[str, ...]
    except_modules: tuple[str, ...] = ()
    allowed: tuple[str, ...] = ()  # named modules inside `banned` that may be imported

    def applies(self, mod: str) -> bool:
        if mod in self.except_modules:
            return False
        if self.where == ("*domain*",):  # entry points (definitions, the CLI) may drive Dagster
            entry = ("pipeline.defs", "pipeline.definitions", "pipeline.cli")
            return not any(mod == e or mod.startswith(e + ".") for e in entry)
        return any(mod == f"pipeline.{w}" or mod.startswith(f"pipeline.{w}.") for w in self.where)


DAGSTER = ("dagster", "pipeline.defs")  # dagster_* packages count as dagster
RULES = [
    Rule("no domain package imports dagster or pipeline.defs", ("*domain*",), DAGSTER),
    Rule(
        "hvac/ is pure numpy: no torch, EnergyPlus, MLflow or RL stack",
        ("hvac",),
        ("torch", "mlflow", "pipeline.virtual_site", "stable_baselines3", "gymnasium", "ctypes"),
    ),
    Rule(
        "site/ is a leaf: it imports nothing of ours but constants and modnn/config (the schema "
        "of [model.fit], checked when the site file is read)",
        ("site",),
        tuple(
            f"pipeline.{p}"
            for p in (
                "trends",
                "modnn",
                "consistency",
                "study",
                "hvac",
                "virtual_site",
                "control",
                "deploy",
                "cli",
                "datasets",
                "sqlmodels",
                "tracking",
                "plots",
                "paths",
            )
        ),
        allowed=("pipeline.modnn.config",),
    ),
    Rule(
        "import direction site <- trends <- modnn <- consistency <- study",
        ("trends",),
        ("pipeline.modnn", "pipeline.consistency", "pipeline.study"),
    ),
    Rule(
        "modnn/config is a leaf too (site/ reads it): constants alone",
        ("modnn.config",),
        ("pipeline",),
        allowed=("pipeline.constants",),
    ),
    Rule(
        "modnn/ does not import the metrics or the study",
        ("modnn",),
        ("pipeline.consistency", "pipeline.study"),
    ),
    Rule("consistency/ does not import the study", ("consistency",), ("pipeline.study",)),
    Rule("deploy/ never imports the simulator", ("deploy",), ("pipeline.virtual_site",)),
    Rule(
        "bms/ runs a bundle with numpy and onnxruntime: no torch, RL stack, MLflow or model code",
        ("bms",),
        ("torch", "stable_baselines3", "gymnasium", "mlflow", "pipeline.modnn", "pipeline.control"),
    ),
    Rule(
        "in bms/ only the virtual BMS imports the simulator",
        ("bms",),
        ("pipeline.virtual_site",),
        except_modules=("pipeline.bms.virtual_device",),
    ),
    Rule(
        "in control/ only the closed-loop evaluation imports the simulator",
        ("control",),
        ("pipeline.virtual_site",),
        except_modules=("pipeline.control.closed_loop",),
    ),
]


def violations(rule: Rule, root: Path = PACKAGE) -> list[str]:
    out = []
    for path in sorted(root.rglob("*.py")):
        mod = module_name(path, root)
        if rule.applies(mod):
            hits = _hits(imports_of(path, root), rule.banned, rule.allowed)
            out += [f"{mod} imports {m}" for m in hits]
    return out


@pytest.mark.parametrize("rule", RULES, ids=[r.name for r in RULES])
def test_house_rule_holds(rule: Rule) -> None:
    assert violations(rule) == []


@pytest.mark.parametrize(
    "source",
    [
        "from dagster import asset\n",
        "import dagster as dg\n",
        "def f():\n    import dagster_duckdb\n",
        "from pipeline.defs.resources import MlflowResource\n",
        "from ..defs import model\n",
        "import importlib\nimportlib.import_module('dagster')\n",
        "__import__('dagster')\n",
    ],
)
def test_the_checker_catches_every_form_of_import(tmp_path: Path, source: str) -> None:
    """The rule has teeth: a domain module that gains any of these is reported."""
    root = tmp_path / "pipeline"
    (root / "modnn").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "modnn" / "__init__.py").write_text("")
    (root / "modnn" / "sneaky.py").write_text(source)
    found = violations(RULES[0], root)
    assert len(found) >= 1 and found[0].startswith("pipeline.modnn.sneaky imports ")


def test_code_location_loads_without_heavy_imports() -> None:
    """torch, mlflow and matplotlib load when an asset runs, not when the code server starts."""
    code = (
        "import sys, pipeline.definitions as d; d.defs(); "
        "print(sorted(m for m in ('torch', 'mlflow', 'matplotlib', 'stable_baselines3') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

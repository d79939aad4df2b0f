"""A small dbt-like loader: one `.sql` file per model in `dbt_like_sql/`, `{{ ref('name') }}`
for dependencies and `{{ var('name') }}` for the constants of `pipeline/constants.py` (so the
SQL writes no third copy of rho, c_p or the step). Each model becomes a DuckDB table of the
same name, or a view when its first line is `-- materialized: view` (as dbt's staging models).

Plain Python (no Dagster): `pipeline.defs.sql_assets` turns these models into assets, and
the CLI runs them directly with `run_models`.
"""

from __future__ import annotations

import graphlib
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.constants import SQL_VARS, STEP_SECONDS
from pipeline.paths import PROJECT_ROOT

SQL_DIR = PROJECT_ROOT / "dbt_like_sql"
_REF = re.compile(r"\{\{\s*ref\(\s*['\"]([A-Za-z_][A-Za-z0-9_]*)['\"]\s*\)\s*\}\}")
_VAR = re.compile(r"\{\{\s*var\(\s*['\"]([A-Za-z_][A-Za-z0-9_]*)['\"]\s*\)\s*\}\}")
_TEMPLATE = re.compile(r"\{\{.*?\}\}|\{%.*?%\}", re.S)
# `-- materialized: view` on a model's first line makes it a view (dbt's materialization)
_MATERIALIZED = re.compile(r"\A\s*--\s*materialized:\s*(table|view)\b")
# derived from the constants, so the SQL can do integer-millisecond arithmetic on the step
VARS: dict[str, float | int] = {**SQL_VARS, "step_ms": STEP_SECONDS * 1000}


class SqlModelError(ValueError):
    pass


@dataclass(frozen=True)
class SqlModel:
    name: str
    path: Path
    sql: str  # as written, with refs

    @property
    def refs(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(_REF.findall(self.sql)))

    @property
    def materialized(self) -> str:
        m = _MATERIALIZED.match(self.sql)
        return m.group(1) if m else "table"

    @property
    def code_version(self) -> str:
        return hashlib.sha256(self.rendered().encode()).hexdigest()[:16]  # constants count too

    def rendered(self) -> str:
        out = _REF.sub(lambda m: m.group(1), _VAR.sub(self._var, self.sql))
        leftover = _TEMPLATE.search(out)
        if leftover:
            line = out[: leftover.start()].count("\n") + 1
            raise SqlModelError(
                f"{self.path}:{line}: unsupported template {leftover.group(0)!r} (only ref(), var())"
            )
        return out

    def _var(self, m: re.Match[str]) -> str:
        try:
            return repr(VARS[m.group(1)])
        except KeyError:
            line = self.sql[: m.start()].count("\n") + 1
            raise SqlModelError(
                f"{self.path}:{line}: unknown var {m.group(1)!r} (known: {sorted(VARS)})"
            ) from None


def load_models(sql_dir: Path = SQL_DIR) -> dict[str, SqlModel]:
    models = {
        p.stem: SqlModel(p.stem, p, p.read_text(encoding="utf-8"))
        for p in sorted(sql_dir.glob("*.sql"))
    }
    if not models:
        raise SqlModelError(f"{sql_dir}: no .sql models found")
    return models


def execution_order(models: dict[str, SqlModel]) -> list[str]:
    """Models in dependency order (refs to non-models are upstream tables, not ordered here)."""
    graph = {name: {r for r in m.refs if r in models} for name, m in models.items()}
    try:
        return list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as e:
        raise SqlModelError(f"dbt_like_sql: cycle between models {e.args[1]}") from e


def run_model(con: Any, model: SqlModel) -> int:
    """Materialise one model as a table or view; return its row count."""
    return _run_model(con, model)


def _run_model(con: Any, model: SqlModel) -> int:
    _create(con, model)
    return int(con.execute(f"select count(*) from {model.name}").fetchone()[0])


def _create(con: Any, model: SqlModel) -> None:
    kind = model.materialized
    existing = con.execute(
        "select table_type from information_schema.tables where table_name = ? "
        "and table_schema = current_schema()",
        [model.name],
    ).fetchone()
    if existing and (existing[0] == "VIEW") != (kind == "view"):  # the model changed kind
        con.execute(f"drop {'view' if existing[0] == 'VIEW' else 'table'} {model.name}")
    con.execute(f"create or replace {kind} {model.name} as\n{model.rendered()}")


def run_models(
    con: Any, models: dict[str, SqlModel] | None = None, count: bool = True
) -> dict[str, int]:
    """Materialise every model in dependency order; their row counts (-1 where not `count`:
    counting a view runs its query)."""
    models = models or load_models()
    out = {}
    for name in execution_order(models):
        if count:
            out[name] = run_model(con, models[name])
        else:
            _create(con, models[name])
            out[name] = -1
    return out

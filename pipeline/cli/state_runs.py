"""Run assets of the Dagster code location from the command line, against the project's state:
what is already materialised is re-used through the IO manager, what is missing is built.

The CLI is an entry point like `pipeline/definitions.py`, so it may drive Dagster; the domain
packages it calls never import Dagster (tests/test_house_rules.py).
"""

from __future__ import annotations

import os
from typing import Any

from pipeline import paths


def instance() -> Any:
    """The instance of DAGSTER_HOME (default state/dagster_home, made on first use)."""
    import dagster as dg

    home = os.environ.get("DAGSTER_HOME") or str(paths.state_dir() / "dagster_home")
    os.makedirs(home, exist_ok=True)
    cfg = paths.PROJECT_ROOT / "config" / "dagster.yaml"
    target = os.path.join(home, "dagster.yaml")
    if not os.path.exists(target) and cfg.exists():
        with open(target, "w") as f:
            f.write(cfg.read_text())
    os.environ["DAGSTER_HOME"] = home
    return dg.DagsterInstance.get()


def default_site() -> str:
    """The site (partition) a command works on: THERMOPILOT_SITE's, else the virtual office."""
    from pipeline.defs.site_resource import SiteResource

    return SiteResource().default_site()


def materialised(inst: Any, key: Any, site: str) -> bool:
    import dagster as dg

    records = inst.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=key, asset_partitions=[site]), limit=1
    ).records
    return bool(records)


def missing_selection(
    defs: Any, inst: Any, target: str, site: str, configured: tuple[str, ...] = ()
) -> Any:
    """`target`, plus every upstream asset never materialised for `site` or given a config
    (`configured`: `--seed 1` must train the seed's agent, not evaluate the stored one), and
    what lies between them."""
    import dagster as dg

    graph = defs.resolve_asset_graph()
    up = dg.AssetSelection.assets(target).upstream().resolve(graph)
    named = {dg.AssetKey(n) for n in configured}
    missing = [k for k in up if k in named or not materialised(inst, k, site)]
    sel: Any = dg.AssetSelection.assets(target)
    if missing:
        between = (
            dg.AssetSelection.assets(*missing).downstream()
            & dg.AssetSelection.assets(target).upstream()
        )
        sel = sel | between
    # a multi-asset (raw_trends: raw_records, site_points) runs whole or not at all
    return sel.required_multi_asset_neighbors()


def materialize(target: str, run_config: dict[str, Any], site: str | None = None) -> dict[str, Any]:
    """Materialise `target` (and what it misses) for `site` (default: default_site()); return
    the values handed on, by asset, and the checks evaluated."""
    import dagster as dg

    from pipeline.definitions import defs as load_defs
    from pipeline.defs.io_manager import JsonIOManager
    from pipeline.defs.partitions import register_sites

    site = site or default_site()
    defs = load_defs()
    inst = instance()
    register_sites(inst, [site])
    sel = missing_selection(defs, inst, target, site, tuple(run_config))
    keys = sel.resolve(defs.resolve_asset_graph())
    ops = {name: v for name, v in run_config.items() if dg.AssetKey(name) in keys}
    result = dg.materialize(
        [*defs.assets, *defs.asset_checks],  # type: ignore[misc]
        selection=sel,
        instance=inst,
        resources=defs.resources,
        run_config={"ops": ops},
        partition_key=site,
        raise_on_error=False,
    )
    failed = [str(e.step_key) for e in result.all_events if e.is_step_failure]
    if failed:
        raise RunFailed(f"the run failed at {', '.join(failed)} (see the log above)")
    io = JsonIOManager()
    values = {k.to_user_string(): io.value(k, site) for k in keys if io.has(k, site)}
    checks = {c.check_name: bool(c.passed) for c in result.get_asset_check_evaluations()}
    return {"values": values, "checks": checks}


class RunFailed(RuntimeError):
    """An asset of the run failed: its log says why."""

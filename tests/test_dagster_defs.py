"""The Dagster wiring: the code location loads, its graph matches the snapshot, and the
ingest group materialises for real (DuckDB, parquet, checks) on small data."""

from __future__ import annotations

import json
import os
from pathlib import Path

import dagster as dg
import pandas as pd

from pipeline.definitions import defs as load_defs
from pipeline.defs import ingest as ingest_defs
from pipeline.defs import sql_assets
from pipeline.defs.io_manager import JsonIOManager
from pipeline.defs.resources import WarehouseResource
from pipeline.defs.site_resource import SiteResource
from tests.dagster_sites import instance_with_sites
from tests.trend_files import wide_frame, wide_site, write_wide

SNAPSHOT = Path(__file__).parent / "snapshots" / "asset_graph.json"


def _graph() -> dict[str, dict]:
    d = load_defs()
    graph = d.resolve_asset_graph()
    out = {}
    for key in sorted(graph.get_all_asset_keys(), key=lambda k: k.to_user_string()):
        node = graph.get(key)
        if not node.is_materializable:
            continue
        out[key.to_user_string()] = {
            "group": node.group_name,
            "deps": sorted(p.to_user_string() for p in node.parent_keys),
            "checks": sorted(c.name for c in node.check_keys),
            "partitions": getattr(node.partitions_def, "name", None),
        }
    # jobs, sensors and schedules are wiring too (names are partition-ready: no site inside)
    out["__jobs__"] = {"names": sorted(j.name for j in d.jobs or [])}  # type: ignore[union-attr]
    out["__sensors__"] = {"names": sorted(x.name for x in d.sensors or [])}  # type: ignore[union-attr]
    out["__schedules__"] = {
        "names": sorted(f"{x.name} {x.cron_schedule}" for x in d.schedules or [])  # type: ignore[union-attr]
    }
    return out


def test_asset_graph_matches_snapshot() -> None:
    """Wiring changes must show up in review: regenerate with UPDATE_SNAPSHOTS=1."""
    graph = _graph()
    if os.environ.get("UPDATE_SNAPSHOTS"):
        SNAPSHOT.parent.mkdir(exist_ok=True)
        SNAPSHOT.write_text(json.dumps(graph, indent=2) + "\n")
    assert graph == json.loads(SNAPSHOT.read_text())


def test_sql_lineage_comes_from_refs() -> None:
    graph = _graph()
    assert graph["stg_trends"]["deps"] == ["raw_trends", "site_points"]
    assert graph["trends_resampled"]["deps"] == ["raw_records", "site_points", "stg_trends"]
    assert graph["clean_15min"]["deps"] == ["trends_15min"]


def test_ingest_group_materialises(tmp_path: Path, isolated_state: Path) -> None:
    site_file = wide_site(tmp_path)
    landing = isolated_state / "landing" / "test-wide"
    landing.mkdir(parents=True)
    df = wide_frame(periods=200)
    df.loc[7, "ZN-T"] = "garbage"
    write_wide(landing, df)
    assets = [
        ingest_defs.raw_trends,
        *sql_assets.sql_model_assets(),
        ingest_defs.clean_15min,
    ]
    result = dg.materialize(
        [*assets, *ingest_defs.CLEAN_CHECKS],
        resources={
            "duckdb": WarehouseResource(database=str(isolated_state / "wh.duckdb")),
            "site": SiteResource(site_file=str(site_file)),
            "io_manager": JsonIOManager(),
        },
        instance=instance_with_sites("test-wide"),
        partition_key="test-wide",
    )
    assert result.success
    mats = {m.asset_key.to_user_string(): m for m in result.get_asset_materialization_events()}
    raw = mats["raw_trends"].materialization.metadata
    assert (raw["rows_in"].value, raw["rows_kept"].value, raw["rows_quarantined"].value) == (
        200,
        199,
        1,
    )
    clean_md = mats["clean_15min"].materialization.metadata
    assert clean_md["dagster/row_count"].value == 200
    assert "data:image/png;base64," in clean_md["plot"].value
    checks = {c.check_name: c.passed for c in result.get_asset_check_evaluations()}
    assert checks == {
        "clean_15min_regular": True,
        "clean_15min_ranges": True,
        "clean_15min_coverage": True,
    }
    parquet = pd.read_parquet(isolated_state / "clean" / "test-wide" / "clean_15min.parquet")
    assert len(parquet) == 200 and parquet["gap_flag"].iloc[5] == 0


def test_a_command_with_an_assets_config_runs_that_asset_again() -> None:
    defs = load_defs()
    """`evaluate-controller --seed 1` passes the agent's config: with every upstream asset
    already materialised, the run must still train (or re-use) the seed's agent and evaluate
    that one, not the stored seed-0 agent with the seed silently ignored."""
    from pipeline.cli.state_runs import missing_selection
    from pipeline.defs.partitions import register_sites

    site = "virtual-office"
    with dg.instance_for_test() as inst:
        register_sites(inst, [site])
        graph = defs.resolve_asset_graph()
        target = "controller_evaluation"
        up = dg.AssetSelection.assets(target).upstream().resolve(graph)

        def selected(configured: tuple[str, ...] = ()) -> set[str]:
            sel = missing_selection(defs, inst, target, site, configured)
            return {k.to_user_string() for k in sel.resolve(graph)}

        assert selected() == {k.to_user_string() for k in up}  # nothing materialised yet
        for k in up:
            if k.to_user_string() != target:
                inst.report_runless_asset_event(dg.AssetMaterialization(k, partition=site))
        assert selected() == {target}
        assert selected(("sac_agent",)) == {"sac_agent", target}
        assert selected(("not_an_upstream_asset",)) == {target}

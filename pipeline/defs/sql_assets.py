"""The SQL models of dbt_like_sql/ as Dagster assets: lineage from `{{ ref() }}`,
code_version from the SQL text, the SQL itself in the definition's metadata (a code block in
a description reads as raw "```sql" in the catalog)."""

import dagster as dg

from pipeline import sqlmodels
from pipeline.defs.partitions import SITES, WAREHOUSE_OP
from pipeline.defs.resources import WarehouseResource


def _sql_asset(model: sqlmodels.SqlModel) -> dg.AssetsDefinition:
    @dg.asset(
        name=model.name,
        group_name="ingest",
        deps=[dg.AssetKey(r) for r in model.refs],
        code_version=model.code_version,
        description=f"SQL model `{model.path.name}`, run in the site's DuckDB warehouse "
        f"(dbt_like_sql/; its SQL is in this asset's metadata).",
        metadata={"sql": dg.MetadataValue.md(f"```sql\n{model.sql.strip()}\n```")},
        kinds={"duckdb", "sql"},
        partitions_def=SITES,
        pool="warehouse",
        op_tags=WAREHOUSE_OP,
    )
    def _run(context: dg.AssetExecutionContext, duckdb: WarehouseResource) -> dg.MaterializeResult:
        with duckdb.get_connection(context.partition_key) as con:
            rows = sqlmodels.run_model(con, model)
            preview = con.execute(f"select * from {model.name} limit 5").df()
        context.log.info(f"{model.name}: {rows} rows")
        return dg.MaterializeResult(
            metadata={
                "dagster/row_count": rows,
                "preview": dg.MetadataValue.md(preview.to_markdown(index=False)),
            }
        )

    return _run


def sql_model_assets() -> list[dg.AssetsDefinition]:
    models = sqlmodels.load_models()
    return [_sql_asset(models[name]) for name in sqlmodels.execution_order(models)]

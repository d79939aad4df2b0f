"""Resources shared by the assets: the DuckDB warehouse, the MLflow tracking/registry store,
the site file and the IO manager that hands values from asset to asset."""

from typing import Any

import dagster as dg
from dagster_duckdb import DuckDBResource

from pipeline import paths
from pipeline.defs.io_manager import JsonIOManager
from pipeline.defs.site_resource import SiteResource


class MlflowResource(dg.ConfigurableResource):
    """Plain `mlflow` pointed at the project's SQLite tracking + registry store.

    The same resource works against an MLflow server: set tracking_uri to its URL.
    """

    tracking_uri: str = ""
    experiment: str = "thermopilot"

    def client(self) -> Any:
        from pipeline.tracking import configure_mlflow

        return configure_mlflow(self.tracking_uri, self.experiment)


def duckdb_resource() -> DuckDBResource:
    return DuckDBResource(database=str(paths.warehouse_path()))


def resources() -> dict[str, Any]:
    return {
        "duckdb": duckdb_resource(),
        "mlflow": MlflowResource(),
        "site": SiteResource(),
        "io_manager": JsonIOManager(),
    }

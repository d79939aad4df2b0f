"""Resources shared by the assets: the DuckDB warehouse, the MLflow tracking/registry store,
the site file and the IO manager that hands values from asset to asset."""

from collections.abc import Iterator
from contextlib import contextmanager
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


class WarehouseResource(dg.ConfigurableResource):
    """The DuckDB warehouse of a site: one file per site (paths.warehouse_path), so two site
    partitions write at the same time; `database` pins one file for every site (tests).
    Connections come from dagster-duckdb's resource, which retries a busy file."""

    database: str = ""

    def path(self, site: str) -> str:
        return self.database or str(paths.warehouse_path(site))

    @contextmanager
    def get_connection(self, site: str) -> Iterator[Any]:
        with DuckDBResource(database=self.path(site)).get_connection() as con:
            yield con


def duckdb_resource() -> WarehouseResource:
    return WarehouseResource()


def resources() -> dict[str, Any]:
    return {
        "duckdb": duckdb_resource(),
        "mlflow": MlflowResource(),
        "site": SiteResource(),
        "io_manager": JsonIOManager(),
    }

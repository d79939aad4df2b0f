"""Reading hand-off values inside assets: the clean table a CleanTable pins, or a Failure
that says its parquet changed since it was materialised (re-materialise clean_15min)."""

import dagster as dg
import pandas as pd

from pipeline.trends.clean_table import CleanTable, CleanTableChanged


def clean_frame(table: CleanTable) -> pd.DataFrame:
    try:
        return table.load()
    except CleanTableChanged as e:
        raise dg.Failure(str(e)) from e

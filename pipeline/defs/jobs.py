"""Jobs. The demo runs in one process: the machine is small, and each step of the
multiprocess executor would pay the import cost again (spawn)."""

import dagster as dg

demo_job = dg.define_asset_job(
    "demo_job",
    selection=dg.AssetSelection.groups("ingest", "model", "control", "deploy"),
    executor_def=dg.in_process_executor,
    description="The whole demo: virtual-site trends -> clean_15min -> model -> consistency "
    "report -> ensemble -> SAC agent -> closed-loop evaluation -> controller bundle + registry.",
)

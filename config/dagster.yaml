# Instance config for the project's local Dagster (copied to $DAGSTER_HOME by the Makefile).
# Runs queue (the daemon starts them): two at a time (this is a 2-core machine), and at most
# one per site partition, so a site's chain never races itself. Each site has its own DuckDB
# file (state/warehouse/<site>.duckdb): the `warehouse` pool may hold one step per core;
# pin THERMOPILOT_DUCKDB to one shared file only with `default_limit: 1`.
storage:
  sqlite:
    base_dir:
      env: DAGSTER_HOME
concurrency:
  runs:
    max_concurrent_runs: 2
    tag_concurrency_limits:
      - key: dagster/partition
        value:
          applyLimitPerUniqueValue: true
        limit: 1
  pools:
    default_limit: 2
run_monitoring:
  enabled: true
telemetry:
  enabled: false

# Instance config for the project's local Dagster (copied to $DAGSTER_HOME by the Makefile).
# SQLite storage is safe with one writer at a time: one run at a time, and the warehouse
# (a single DuckDB file) is a pool of one so two steps never write to it at once.
storage:
  sqlite:
    base_dir:
      env: DAGSTER_HOME
concurrency:
  runs:
    max_concurrent_runs: 1
  pools:
    default_limit: 1
run_monitoring:
  enabled: true
telemetry:
  enabled: false

# Dagster instance on PostgreSQL (dagster-postgres): run, event-log and schedule storage in
# one database, so several runs (and the multiprocess, Celery or Kubernetes step processes
# inside them) write at the same time. Copy to $DAGSTER_HOME/dagster.yaml.
#
# The server comes from the environment (Dagster's `env:` has no default, so the caller sets
# them; `make fleet-demo` and tests/pg_server.py use these defaults):
#   THERMOPILOT_PG_HOST=127.0.0.1  THERMOPILOT_PG_PORT=5432  THERMOPILOT_PG_USER=postgres
#   THERMOPILOT_PG_PASSWORD=       THERMOPILOT_PG_DAGSTER_DB=dagster
# MLflow keeps its tracking and registry store on the same server (its own database):
#   mlflow server --backend-store-uri postgresql+psycopg2://postgres@127.0.0.1:5432/mlflow \
#     --default-artifact-root file://$THERMOPILOT_STATE/mlflow/artifacts --host 127.0.0.1
#   MLFLOW_TRACKING_URI=http://127.0.0.1:5000
storage:
  postgres:
    postgres_db:
      hostname:
        env: THERMOPILOT_PG_HOST
      port:
        env: THERMOPILOT_PG_PORT
      username:
        env: THERMOPILOT_PG_USER
      password:
        env: THERMOPILOT_PG_PASSWORD
      db_name:
        env: THERMOPILOT_PG_DAGSTER_DB
      # psycopg2 (psycopg2-binary, what dagster-postgres requires): SQLAlchemy 2.1 would
      # otherwise pick psycopg 3 for a bare postgresql://
      scheme: postgresql+psycopg2
# Runs are queued and started by the daemon; on Postgres several may run at once, at most one
# per site partition (a site's chain never races itself). Each site has its own DuckDB file
# (state/warehouse/<site>.duckdb), so the `warehouse` pool (`pool=` on the ops that write it)
# may hold a step per core; with one shared file (THERMOPILOT_DUCKDB) set `default_limit: 1`.
# Per-run step limits are in the executor's run config (config/executors/).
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

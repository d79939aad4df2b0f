# Run config: Dagster's multiprocess executor (the default for a fleet run), for a job whose
# executor_def is `dg.multiprocess_executor`. Pass it as the run config
# (`dagster job launch -c config/executors/multiprocess.yaml`, the launchpad, or
# `execute_job(..., run_config=...)`), or bake it in at load time:
#   dg.multiprocess_executor.configured(yaml.safe_load(open(F))["execution"]["config"])
# Tested by tests/test_postgres_backend.py (a two-site job on Postgres) and
# tests/test_executor_configs.py (the schema of the executor).
execution:
  config:
    # steps of one run at a time: 2 cores here; raise it on a bigger machine
    max_concurrent: 2
    # fork a preloaded server instead of paying the imports again in every step
    start_method:
      forkserver:
        preload_modules:
          - pipeline.definitions
    # inside a run: one step at a time writes the warehouse (ops tagged
    # thermopilot/warehouse), and one heavy step (training, SAC, EnergyPlus) at a time.
    # Across runs, the instance's `warehouse` pool (config/dagster-postgres.yaml,
    # concurrency.pools) holds the line: its slots are claimed in the run storage.
    tag_concurrency_limits:
      - key: thermopilot/warehouse
        limit: 1
      - key: thermopilot/heavy
        limit: 1
    retries:
      disabled: {}

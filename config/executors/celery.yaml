# Run config: Dagster's Celery executor (dagster-celery), for a job whose executor_def is
# `dagster_celery.celery_executor`: each step becomes a Celery task on the `dagster` queue,
# run by whichever worker takes it. Broker and result backend are Redis (Debian's
# redis-server); the run and its steps share the Dagster instance, so use Postgres
# (config/dagster-postgres.yaml) when workers run on other machines.
#
#   export THERMOPILOT_CELERY_BROKER=redis://127.0.0.1:6379/0
#   export THERMOPILOT_CELERY_BACKEND=redis://127.0.0.1:6379/1
#   redis-server --port 6379 &
#   dagster-celery worker start -A dagster_celery.app -y config/executors/celery.yaml -- -c 2
#   dagster job launch ... -c config/executors/celery.yaml
#
# The worker reads the same file (`-y`), so broker and backend are named once. Tested by
# tests/test_celery_executor.py (redis-server and a worker started by the test).
execution:
  config:
    broker:
      env: THERMOPILOT_CELERY_BROKER
    backend:
      env: THERMOPILOT_CELERY_BACKEND
    config_source:
      # a step is long (seconds to minutes): take one task at a time, acknowledge it when done
      worker_prefetch_multiplier: 1
      task_acks_late: true
      broker_connection_retry_on_startup: true

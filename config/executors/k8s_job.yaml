# Run config: dagster-k8s's `k8s_job_executor` (each step in its own Kubernetes Job), for a
# job whose executor_def is `dagster_k8s.k8s_job_executor`, on a deployment made with
# deploy/helm/values.yaml (K8sRunLauncher: each run in a Job, steps in Jobs beside it).
# NOT run here (no cluster); tests/test_executor_configs.py checks it against the
# executor's own config schema.
execution:
  config:
    max_concurrent: 4          # step Jobs of one run at a time
    job_namespace: thermopilot
    image_pull_policy: IfNotPresent
    env_secrets:
      - thermopilot-postgres   # THERMOPILOT_PG_* and MLFLOW_TRACKING_URI
    env_vars:
      - THERMOPILOT_STATE=/data/state
    volume_mounts:
      - name: state
        mount_path: /data/state
    volumes:
      - name: state
        persistent_volume_claim:
          claim_name: thermopilot-state   # ReadWriteMany: parquet, warehouses, bundles
    tag_concurrency_limits:
      - key: thermopilot/warehouse
        limit: 1
      - key: thermopilot/heavy
        limit: 2
    step_k8s_config:
      container_config:
        resources:
          requests:
            cpu: "1"
            memory: 2Gi
          limits:
            memory: 6Gi

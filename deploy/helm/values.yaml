# Values for Dagster's Helm chart (`helm repo add dagster https://dagster-io.github.io/helm`;
# `helm upgrade --install thermopilot dagster/dagster -f deploy/helm/values.yaml -n thermopilot`):
# the ThermoPilot code location as a user deployment, runs launched as Kubernetes Jobs
# (K8sRunLauncher) whose steps run in Jobs of their own (k8s_job_executor with
# config/executors/k8s_job.yaml), run/event/schedule storage on an external PostgreSQL
# (the same server holds MLflow's database; `mlflow server` runs beside it).
# NOT deployed here (no cluster): tests/test_executor_configs.py parses it and checks the
# keys the chart reads. Secrets named here are made by the operator, e.g.
#   kubectl -n thermopilot create secret generic thermopilot-postgres \
#     --from-literal=postgresql-password=... --from-literal=THERMOPILOT_PG_PASSWORD=...
global:
  postgresqlSecretName: thermopilot-postgres
  serviceAccountName: thermopilot

serviceAccount:
  create: true
  name: thermopilot

generatePostgresqlPasswordSecret: false
generateCeleryConfigSecret: false

dagsterWebserver:
  replicaCount: 1
  service:
    type: ClusterIP
    port: 80
  envSecrets:
    - name: thermopilot-postgres

dagster-user-deployments:
  enabled: true
  enableSubchart: true
  imagePullSecrets: []
  deployments:
    - name: thermopilot
      image:
        repository: ghcr.io/example/thermopilot   # the project's image: pip install -e . + sites/
        tag: "0.1.0"
        pullPolicy: IfNotPresent
      dagsterApiGrpcArgs:
        - "--module-name"
        - "pipeline.definitions"
      port: 3030
      includeConfigInLaunchedRuns:
        enabled: true
      env:
        THERMOPILOT_STATE: /data/state
        THERMOPILOT_SITES: /data/sites
        MLFLOW_TRACKING_URI: http://thermopilot-mlflow:5000
      envSecrets:
        - name: thermopilot-postgres
      volumeMounts:
        - name: state
          mountPath: /data/state
      volumes:
        - name: state
          persistentVolumeClaim:
            claimName: thermopilot-state
      resources:
        requests:
          cpu: 500m
          memory: 1Gi

runLauncher:
  type: K8sRunLauncher
  config:
    k8sRunLauncher:
      imagePullPolicy: IfNotPresent
      jobNamespace: thermopilot
      loadInclusterConfig: true
      envConfigMaps: []
      envSecrets:
        - name: thermopilot-postgres
      envVars:
        - THERMOPILOT_STATE=/data/state
      volumeMounts:
        - name: state
          mountPath: /data/state
      volumes:
        - name: state
          persistentVolumeClaim:
            claimName: thermopilot-state
      labels:
        app.kubernetes.io/part-of: thermopilot
      failPodOnRunFailure: true

# external PostgreSQL: run, event-log and schedule storage (dagster-postgres); MLflow's
# backend store is another database on the same server
postgresql:
  enabled: false
  postgresqlHost: thermopilot-postgres.thermopilot.svc.cluster.local
  postgresqlUsername: thermopilot
  postgresqlPassword: ""          # from the secret global.postgresqlSecretName
  postgresqlDatabase: dagster
  postgresqlParams: {}
  service:
    port: 5432

rabbitmq:
  enabled: false
redis:
  enabled: false
flower:
  enabled: false

dagsterDaemon:
  enabled: true
  runCoordinator:
    enabled: true
    type: QueuedRunCoordinator
    config:
      queuedRunCoordinator:
        maxConcurrentRuns: 8     # several sites at once: each run is its own Job
        tagConcurrencyLimits:
          - key: dagster/partition   # one run per site partition at a time
            value:
              applyLimitPerUniqueValue: true
            limit: 1
  runMonitoring:
    enabled: true

concurrency:
  enabled: true
  pools:
    defaultLimit: 1              # one writer per warehouse pool
    granularity: op

telemetry:
  enabled: false

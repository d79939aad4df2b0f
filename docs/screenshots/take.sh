#!/bin/bash
# usage: docs/screenshots/take.sh PROJECT_DIR OUT_DIR  (after make demo; needs Debian chromium)
# 127.0.0.2: Dagster shows a newsletter dialog only on 127.0.0.1/localhost
# screenshots of the Dagster asset graph and the MLflow registry after the demo (state in $1)
set -u
ROOT=$1; OUT=$2; mkdir -p $OUT
cd $ROOT
export THERMOPILOT_STATE=$ROOT/state DAGSTER_HOME=$ROOT/state/dagster_home
.venv/bin/dagster-webserver -h 127.0.0.2 -p 3333 -w workspace.yaml > /tmp/dw.log 2>&1 &
DW=$!
.venv/bin/mlflow ui --host 127.0.0.1 --port 5055 --backend-store-uri sqlite:///$ROOT/state/mlflow/mlflow.db --default-artifact-root $ROOT/state/mlflow/artifacts > /tmp/mlf.log 2>&1 &
ML=$!
for i in $(seq 1 60); do curl -s -o /dev/null http://127.0.0.2:3333/server_info && break; sleep 2; done
for i in $(seq 1 60); do curl -s -o /dev/null http://127.0.0.1:5055/ && break; sleep 2; done
C="chromium --headless --no-sandbox --disable-gpu --disable-background-networking --window-size=1600,1000 --virtual-time-budget=20000"
$C --screenshot=$OUT/dagster_asset_graph.png "http://127.0.0.2:3333/asset-groups/model" 2>/dev/null
$C --screenshot=$OUT/dagster_assets.png "http://127.0.0.2:3333/assets" 2>/dev/null
$C --screenshot=$OUT/mlflow_models.png "http://127.0.0.1:5055/#/models" 2>/dev/null
$C --screenshot=$OUT/mlflow_controller.png "http://127.0.0.1:5055/#/models/virtual-office-controller" 2>/dev/null
$C --screenshot=$OUT/mlflow_pimodnn.png "http://127.0.0.1:5055/#/models/virtual-office-pimodnn" 2>/dev/null
kill $DW $ML
ls -la $OUT

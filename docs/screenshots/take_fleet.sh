#!/bin/bash
# usage: docs/screenshots/take_fleet.sh PROJECT_DIR STATE_DIR OUT_DIR  (after make fleet-demo;
# needs Debian chromium). Starts `thermopilot fleet ui --backend postgres` on 127.0.0.2
# (Dagster shows a newsletter dialog only on 127.0.0.1/localhost) and photographs the site
# partitions, the runs and the fleet_summary table and plot (click_shot.py opens them).
set -u
ROOT=$1; STATE=$2; OUT=$3; mkdir -p "$OUT"
cd "$ROOT"
export THERMOPILOT_STATE=$STATE
setsid .venv/bin/thermopilot fleet ui --backend postgres --host 127.0.0.2 --port 3333 > /tmp/fleet-ui.log 2>&1 &
UI=$!
for i in $(seq 1 90); do curl -s -o /dev/null http://127.0.0.2:3333/server_info && break; sleep 2; done
sleep 10
C="chromium --headless --no-sandbox --disable-gpu --disable-background-networking --window-size=1600,1100 --virtual-time-budget=25000"
$C --screenshot="$OUT/fleet_partitions.png" "http://127.0.0.2:3333/assets/sac_agent?view=partitions" 2>/dev/null
# the table and the plot are markdown metadata: open each ([Show Markdown]) before the shot
P="$ROOT/.venv/bin/python $ROOT/docs/screenshots/click_shot.py"
$P "http://127.0.0.2:3333/assets/fleet_summary" "$OUT/fleet_summary_table.png" "[Show Markdown]" 0
$P "http://127.0.0.2:3333/assets/fleet_summary" "$OUT/fleet_summary_plot.png" "[Show Markdown]" 1
$C --screenshot="$OUT/fleet_runs.png" "http://127.0.0.2:3333/runs" 2>/dev/null
kill -INT -- -$UI; sleep 20; kill -- -$UI 2>/dev/null
ls -la "$OUT"

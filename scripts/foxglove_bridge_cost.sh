#!/usr/bin/env bash
# The Foxglove bridge's cost on the operator (README, "Watching the stream"): one run of both
# daemons on loopback (office1.pcd, F2), with 0, 1 and 4 Foxglove subscribers in turn, then 0 again
# (the spread between the two 0 phases is the machine's own); the load average before and after.
#   scripts/foxglove_bridge_cost.sh [SECONDS_PER_PHASE=12] [PORT=24300]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BIN_DIR:-$ROOT/build/bin}
SECS=${1:-12} PORT=${2:-24300}
MAP=${FOVEA_DATA_DIR:-$ROOT/../shared/data}/pcl/office1.pcd
WORK=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; rm -rf "$WORK"; }
trap cleanup EXIT
"$BIN/remote_server" --config "$ROOT/config/server.yaml" --map "$MAP" --port "$PORT" --log-level warn \
  --set server.listen_address=127.0.0.1 > "$WORK/server.log" 2>&1 &
pids+=($!)
for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/$PORT) 2>/dev/null && break; sleep 0.1; done
"$BIN/operator_client" --config "$ROOT/config/client.yaml" --server "127.0.0.1:$PORT" --profile F2 \
  --foxglove $((PORT + 20)) --duration $((SECS * 4 + 30)) --stats-out "$WORK/stats.jsonl" --log-level info \
  > "$WORK/client.log" 2>&1 &
cpid=$!
pids+=($cpid)
for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/$((PORT + 20))) 2>/dev/null && break; sleep 0.1; done
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg) ($(nproc) cores)"
(cd "$ROOT/tests/web" && node bridge_cost.mjs "ws://127.0.0.1:$((PORT + 20))" "$WORK/stats.jsonl" "$SECS")
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
kill -INT $cpid 2>/dev/null || true
wait $cpid || true
grep "foxglove:" "$WORK/client.log" | tail -1

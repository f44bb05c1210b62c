#!/usr/bin/env bash
# The paper's Teleop trial (§6) over real sockets on loopback: remote_server drives the simulated
# Panda; operator_client replays a recorded motion-controller trace (engage, three balls picked and
# dropped into a bowl) while streaming the foveated map. The last output line is JSON:
#   {"targets":[{"name":...,"error_mm":x},...],"task_time_s":x,"cmd_to_state_p99_ms":x}
#   scripts/pick_and_place.sh [--profile F2] [--port 47950]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BUILD_DIR:-$ROOT/build}/bin
MAP=$ROOT/../shared/data/pcl/office1.pcd
PROFILE=F2
PORT=47950
while [[ $# -gt 0 ]]; do
  case $1 in
    --profile) PROFILE=$2; shift 2 ;;
    --port) PORT=$2; shift 2 ;;
    --map) MAP=$2; shift 2 ;;
    *) echo "pick_and_place: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ -x $BIN/remote_server ]] || "$ROOT/scripts/setup.sh" >&2
TRACE=$ROOT/config/teleop/pick_and_place.csv
TARGETS=$ROOT/config/teleop/pick_and_place_targets.csv
DURATION=$(python3 -c "import csv;r=[l for l in open('$TRACE') if l[:1].isdigit()];print(float(r[-1].split(',')[0])+2)")
OUT=$(mktemp -d)
trap 'kill $SRV 2>/dev/null; wait $SRV 2>/dev/null; rm -rf "$OUT"' EXIT
"$BIN/remote_server" --config "$ROOT/config/server.yaml" --map "$MAP" --port "$PORT" \
  --set server.listen_address=127.0.0.1 --log-level warn >"$OUT/server.log" 2>&1 &
SRV=$!
for _ in $(seq 50); do (exec 3<>/dev/tcp/127.0.0.1/$PORT) 2>/dev/null && break; sleep 0.1; done
echo "pick_and_place: replaying $TRACE (${DURATION} s) with profile $PROFILE" >&2
"$BIN/operator_client" --server "127.0.0.1:$PORT" --profile "$PROFILE" --duration "$DURATION" \
  --controller "trace:$TRACE" --teleop-targets "$TARGETS" --stats-out "$OUT/stats.jsonl" --log-level warn >&2
python3 - "$OUT/stats.jsonl" <<'PY'
import json, sys
s = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
t = s["teleop"]
for r in t["targets"]:
    print("target %-12s error %6.2f mm" % (r["name"], r["error_mm"]), file=sys.stderr)
print("frames %d at %.1f fps, m2p p50 %s ms; command-to-state p50 %s ms" % (s["frames"], s["fps"],
      s["motion_to_photon_ms"]["p50"], t["cmd_to_state_ms"]["p50"]), file=sys.stderr)
print(json.dumps({"targets": t["targets"], "task_time_s": t["task_time_s"], "cmd_to_state_p99_ms": t["cmd_to_state_p99_ms"]}))
PY

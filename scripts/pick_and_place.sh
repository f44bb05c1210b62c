#!/usr/bin/env bash
# The paper's Teleop trial (§6) over real sockets on loopback: remote_server drives the simulated
# Panda; operator_client replays a recorded motion-controller trace (engage, three balls picked and
# dropped into a bowl) while streaming the foveated map. Progress every 10 s and, at the end, each
# target's error and a verdict on stderr: "pick_and_place: PASS" when all 7 targets are reached
# within 5 mm (exit 0), else FAIL (exit 1). The last stdout line is JSON:
#   {"targets":[{"name":...,"error_mm":x},...],"task_time_s":x,"cmd_to_state_p99_ms":x,"pass":true}
#   scripts/pick_and_place.sh [--profile F2] [--port 47950]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BUILD_DIR:-$ROOT/build}/bin
MAP=$ROOT/../shared/data/pcl/office1.pcd
PROFILE=F2
PORT=47950
MAX_ERROR_MM=5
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
CLI=""
trap 'kill $CLI $SRV 2>/dev/null; wait $SRV 2>/dev/null; rm -rf "$OUT"' EXIT
"$BIN/remote_server" --config "$ROOT/config/server.yaml" --map "$MAP" --port "$PORT" \
  --set server.listen_address=127.0.0.1 --log-level warn >"$OUT/server.log" 2>&1 &
SRV=$!
for _ in $(seq 50); do (exec 3<>/dev/tcp/127.0.0.1/$PORT) 2>/dev/null && break; sleep 0.1; done
echo "pick_and_place: replaying $TRACE (${DURATION} s) with profile $PROFILE; progress every 10 s" >&2
"$BIN/operator_client" --server "127.0.0.1:$PORT" --profile "$PROFILE" --duration "$DURATION" \
  --controller "trace:$TRACE" --teleop-targets "$TARGETS" --stats-out "$OUT/stats.jsonl" --log-level warn >&2 &
CLI=$!
# Progress from the client's JSON lines (one a second): time, frames, robot.
t0=$SECONDS
while kill -0 $CLI 2>/dev/null; do
  sleep 1
  (( (SECONDS - t0) % 10 == 0 )) || continue
  tail -n 1 "$OUT/stats.jsonl" 2>/dev/null | python3 -c '
import json, sys
try: s = json.loads(sys.stdin.read())
except ValueError: sys.exit()
r = s.get("robot") or {}
state = "no robot state" if not r else ("control held by this operator" if r.get("holding_control") else "control not held") + (", watchdog stop" if r.get("watchdog_tripped") else "")
print("pick_and_place: %3.0f / %s s, %.1f fps, robot: %s" % (s["t_s"], sys.argv[1], s["fps"], state), file=sys.stderr)' "$DURATION"
done
wait $CLI || { echo "pick_and_place: FAIL (operator_client exited $?; server log: $(tail -2 "$OUT/server.log"))" >&2; exit 1; }
python3 - "$OUT/stats.jsonl" "$MAX_ERROR_MM" <<'PY'
import json, sys
s = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
limit = float(sys.argv[2])
t = s["teleop"]
for r in t["targets"]:
    print("target %-12s error %6.2f mm%s" % (r["name"], r["error_mm"], "" if r["error_mm"] <= limit else "  > %.0f mm" % limit), file=sys.stderr)
print("frames %d at %.1f fps, m2p p50 %s ms; command-to-state p50 %s ms" % (s["frames"], s["fps"],
      s["motion_to_photon_ms"]["p50"], t["cmd_to_state_ms"]["p50"]), file=sys.stderr)
hit = sum(1 for r in t["targets"] if r["error_mm"] <= limit)
ok = hit == len(t["targets"]) == 7 and t["cmd_to_state_p99_ms"] is not None
p99 = t["cmd_to_state_p99_ms"]
print("pick_and_place: %s (%d/7 targets within %.0f mm, task %.1f s, command-to-state p99 %s)" % (
      "PASS" if ok else "FAIL", hit, limit, t["task_time_s"], "none" if p99 is None else "%.1f ms" % p99), file=sys.stderr)
print(json.dumps({"targets": t["targets"], "task_time_s": t["task_time_s"], "cmd_to_state_p99_ms": t["cmd_to_state_p99_ms"],
                  "pass": ok}))
sys.exit(0 if ok else 1)
PY

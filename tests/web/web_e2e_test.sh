#!/usr/bin/env bash
# The Foxglove bridge and the web view end to end: a real remote_server streams office1.pcd on
# loopback to a real operator_client with --foxglove (and --web), and a client we did not write
# looks at it:
#   client   Node + @foxglove/ws-protocol's FoxgloveClient: channels, schemas, ≥ 20 clouds whose point
#            counts equal the client's own dumps of the same frames, a joint state, a statistics line
#   browser  Debian's chromium (headless, puppeteer-core) on --web: frames, pixels, plots, screenshots
#   stalled  a Foxglove client that stops reading for 10 s: the operator's fps and m2p unchanged
#   live     the live fused room (remote_server --source synthetic --scene living_room, started once
#            the Foxglove client watches): clouds from the first fused frames on, growing with the
#            map, and chromium's screenshot not blank
#   web_e2e_test.sh MODE BIN_DIR SOURCE_DIR DATA_DIR OUT_DIR        (exit 77 = skipped)
# Missing tools (tests/web/node_modules, chromium) fail under FOVEA_REQUIRE_DATA=1: setup.sh installs them.
set -uo pipefail
MODE=$1 BIN=$(realpath -m "$2") SRC=$(realpath -m "$3") DATA=$(realpath -m "$4") OUT=$(realpath -m "$5")
MAP=$DATA/pcl/office1.pcd
skip() {
  [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]] && { echo "FAIL: $* (required: run scripts/setup.sh)"; exit 1; }
  echo "SKIP: $*"; exit 77
}
[[ $MODE == live || -f $MAP ]] || skip "test data missing: $MAP"
command -v node > /dev/null || skip "node is missing (Debian's nodejs)"
[[ -d $SRC/tests/web/node_modules/@foxglove/ws-protocol ]] || skip "tests/web/node_modules missing (npm ci in tests/web)"
if [[ $MODE == browser || $MODE == live ]]; then
  [[ -x ${CHROMIUM:-/usr/bin/chromium} ]] || skip "chromium is missing (Debian's chromium)"
  [[ -f $BIN/../web/three.module.js ]] || skip "the web view is not built ($BIN/../web: npm ci in operator_client/web)"
fi
case $MODE in
  client) PORT=24200 ;;  # +1..+6 region streams, +20 foxglove, +21 web
  browser) PORT=24230 ;;
  stalled) PORT=24260 ;;
  live) PORT=24330 ;;
  *) echo "unknown mode $MODE"; exit 2 ;;
esac
FOX=$((PORT + 20)) WEB=$((PORT + 21))  # the server uses PORT+1.. for its region streams
WORK=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; wait 2>/dev/null; rm -rf "$WORK"; }
trap cleanup EXIT
fail() { echo "FAIL: $*"; exit 1; }

map_args=(--map "$MAP")
[[ $MODE == live ]] && map_args=(--source synthetic --scene living_room)  # fused as it streams
start_server() {
  "$BIN/remote_server" --config "$SRC/config/server.yaml" "${map_args[@]}" --port $PORT --log-level warn \
    --set server.listen_address=127.0.0.1 > "$WORK/server.log" 2>&1 &
  pids+=($!)
  for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/$PORT) 2>/dev/null && break; sleep 0.1; done
}
# The live room is watched from its first fused frame: the server starts once the Foxglove client
# has subscribed (the operator_client retries until then), not before the client is up.
[[ $MODE == live ]] || start_server

args=(--config "$SRC/config/client.yaml" --server 127.0.0.1:$PORT --profile F2 --foxglove $FOX
      --stats-out "$WORK/stats.jsonl" --log-level info)
case $MODE in
  client) args+=(--duration 14 --dump-pcd "$WORK/dump" --dump-format ply --set output.dump_every=1) ;;
  browser) args+=(--duration 120 --web $WEB) ;;  # stopped by SIGINT once the browser is done
  # The synthetic world is y up (docs/CAPTURE.md), the room in front of the origin along -z: the web
  # view's first camera (viewer.*) at eye height looking into it, as for any y-up map (docs/VIEWER.md).
  live) args+=(--duration 120 --web $WEB --set "viewer.eye_m=[0,1.5,1.2]" --set "viewer.target_m=[0,0.6,-1.8]"
              --set "viewer.up=[0,1,0]") ;;
  stalled) args+=(--duration 120) ;;
esac
mkdir -p "$WORK/dump"
"$BIN/operator_client" "${args[@]}" > "$WORK/client.log" 2>&1 &
cpid=$!
pids+=($cpid)
for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/$FOX) 2>/dev/null && break; sleep 0.1; done
cd "$SRC/tests/web"
case $MODE in
  client) node foxglove_client_test.mjs ws://127.0.0.1:$FOX "$WORK/received.json" || { tail -20 "$WORK/client.log"; fail "foxglove client"; } ;;
  browser) node browser_test.mjs http://127.0.0.1:$WEB/ "$OUT" || { tail -20 "$WORK/client.log"; fail "browser"; } ;;
  live)
    node live_room_test.mjs ws://127.0.0.1:$FOX http://127.0.0.1:$WEB/ "$OUT" &
    npid=$!
    pids+=($npid)
    for _ in $(seq 100); do grep -q "subscribed to /fovea/cloud" "$WORK/client.log" && break; sleep 0.1; done
    start_server
    wait $npid || { tail -20 "$WORK/client.log"; fail "live room"; } ;;
  stalled) node stalled_client_test.mjs ws://127.0.0.1:$FOX "$WORK/stats.jsonl" || { tail -20 "$WORK/client.log"; fail "stalled client"; } ;;
esac
[[ $MODE == client ]] || kill -INT $cpid 2>/dev/null
wait $cpid; rc=$?
[[ $rc == 0 ]] || { tail -20 "$WORK/client.log"; fail "operator_client exited with $rc"; }
grep "foxglove:" "$WORK/client.log" | tail -3
if [[ $MODE == client ]]; then
  # Every cloud received has the point count of the client's own dump of that frame (PLY, all
  # regions), and the statistics count at least as many frames as were received.
  python3 - "$WORK/received.json" "$WORK/dump" "$WORK/stats.jsonl" <<'PY' || fail "clouds against the client's frames"
import json, os, sys
got = json.load(open(sys.argv[1]))
def vertices(path):
    with open(path, "rb") as f:
        for line in f:
            if line.startswith(b"element vertex"): return int(line.split()[2])
            if line.startswith(b"end_header"): break
    raise ValueError(path)
matched = 0
for c in got["clouds"]:
    p = os.path.join(sys.argv[2], "frame_%d.ply" % c["frame"])
    assert os.path.exists(p), "no dump of frame %d" % c["frame"]
    n = vertices(p)
    assert n == c["points"], "frame %d: %d points over the bridge, %d in the client's frame" % (c["frame"], c["points"], n)
    matched += 1
lines = [json.loads(l) for l in open(sys.argv[3]) if l.strip()]
summary = lines[-1]
assert summary.get("summary") and summary["frames"] >= matched, (summary.get("frames"), matched)
assert matched >= 20
print("%d clouds matched the client's frames point for point (client: %d frames)" % (matched, summary["frames"]))
PY
fi
echo "PASS"

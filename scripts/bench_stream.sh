#!/usr/bin/env bash
# Streaming benchmark on loopback: a remote_server with a static map and N operator_clients per
# profile, each with the scripted gaze; prints each operator's frame rate, bandwidth and latency
# and writes results/stream_bench.json.
#   scripts/bench_stream.sh [--map FILE | --scene living_room|office|balloon] [--profiles "F0 F1 F2 F3 FREF"]
#                           [--operators "1 4"] [--duration S] [--port P] [--set key=value]
# --scene streams the live surfel map fused from the synthetic RGB-D scene instead of a static map.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BUILD_DIR:-$ROOT/build}/bin
MAP=$ROOT/../shared/data/pcl/office1.pcd
SCENE=""
PROFILES="F2"
OPERATORS="1 4"
DURATION=10
PORT=47900
EXTRA=()
while [[ $# -gt 0 ]]; do
  case $1 in
    --map) MAP=$2; shift 2 ;;
    --scene) SCENE=$2; shift 2 ;;
    --profiles) PROFILES=$2; shift 2 ;;
    --operators) OPERATORS=$2; shift 2 ;;
    --duration) DURATION=$2; shift 2 ;;
    --port) PORT=$2; shift 2 ;;
    --set) EXTRA+=(--set "$2"); shift 2 ;;
    *) echo "bench_stream: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ -x $BIN/remote_server ]] || "$ROOT/scripts/setup.sh"
OUT=$ROOT/results/stream_bench
mkdir -p "$OUT"
if [[ -n $SCENE ]]; then SRC_ARGS=(--source synthetic --scene "$SCENE"); MAP="synthetic:$SCENE (fused live)"; else SRC_ARGS=(--map "$MAP"); fi
"$BIN/remote_server" --config "$ROOT/config/server.yaml" "${SRC_ARGS[@]}" --port "$PORT" --log-level warn \
  --set server.listen_address=127.0.0.1 "${EXTRA[@]}" &
SRV=$!
trap 'kill $SRV 2>/dev/null; wait $SRV 2>/dev/null || true' EXIT
for _ in $(seq 50); do (exec 3<>/dev/tcp/127.0.0.1/$PORT) 2>/dev/null && break; sleep 0.1; done
for p in $PROFILES; do
  for n in $OPERATORS; do
    pids=()
    for i in $(seq "$n"); do
      "$BIN/operator_client" --server "127.0.0.1:$PORT" --profile "$p" --duration "$DURATION" --name "op$i" \
        --set operator.gaze_seed="$i" --stats-out "$OUT/${p}_n${n}_op$i.jsonl" --log-level warn &
      pids+=($!)
    done
    for pid in "${pids[@]}"; do wait "$pid"; done
  done
done
python3 - "$OUT" "$PROFILES" "$OPERATORS" "$MAP" <<'PY'
import json, sys, glob, os
out, profiles, operators, mapfile = sys.argv[1], sys.argv[2].split(), sys.argv[3].split(), sys.argv[4]
rows = []
print("%-5s %3s %4s %7s %9s %10s %9s %9s %9s %9s %7s" % ("prof", "ops", "op", "fps", "points", "MB/s", "m2p_p50", "m2p_p99", "c2r_p50", "c2r_p99", "drops"))
for p in profiles:
    for n in operators:
        for f in sorted(glob.glob(os.path.join(out, "%s_n%s_op*.jsonl" % (p, n)))):
            s = json.loads(open(f).read().strip().splitlines()[-1])
            op = f.rsplit("_op", 1)[1].split(".")[0]
            g = lambda k, q: s[k][q] if s[k][q] is not None else float("nan")
            rows.append({"profile": p, "operators": int(n), "operator": int(op), "fps": s["fps"],
                         "points_per_frame": s["mean_points_per_frame"], "bandwidth_MBps": s["bandwidth_MBps"],
                         "m2p_p50_ms": g("motion_to_photon_ms", "p50"), "m2p_p99_ms": g("motion_to_photon_ms", "p99"),
                         "c2r_p50_ms": g("capture_to_ready_ms", "p50"), "c2r_p99_ms": g("capture_to_ready_ms", "p99"),
                         "dropped_frames": s["dropped_frames"]})
            r = rows[-1]
            print("%-5s %3d %4d %7.1f %9.0f %10.2f %9.1f %9.1f %9.1f %9.1f %7d" % (p, r["operators"], r["operator"], r["fps"],
                  r["points_per_frame"], r["bandwidth_MBps"], r["m2p_p50_ms"], r["m2p_p99_ms"], r["c2r_p50_ms"], r["c2r_p99_ms"], r["dropped_frames"]))
json.dump({"map": mapfile, "rows": rows}, open(os.path.join(os.path.dirname(out), "stream_bench.json"), "w"), indent=1)
PY

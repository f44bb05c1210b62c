#!/usr/bin/env bash
# Streaming benchmark on loopback: a remote_server with a static map and N operator_clients per
# profile, each with the scripted gaze; prints each operator's frame rate, bandwidth and latency,
# a verdict against the streaming target, and writes OUT/stream_bench.json (+ per-run JSON lines).
#   scripts/bench_stream.sh [--map FILE [--tiles N] | --scene living_room|office|balloon [--scene-frames N]] [--profiles "F0 F1 F2 F3 FREF"]
#                           [--operators "1 4"] [--duration S] [--port P] [--out DIR] [--set key=value]
# --tiles N streams a larger map made of N x N copies of the map (fovea_tile_map; office1 4 x 4 =
# 4.1 M points), written to OUT/map_NxN.pcd.
# --scene streams the live surfel map fused from the synthetic RGB-D scene instead of a static map;
# with --scene-frames N the scene ends after N frames and the runs start once the server says the
# map is complete (its progress lines are shown meanwhile), so that every profile streams the same map.
# --out defaults to results/ in the source tree (the benchmark record); the script names it at the end.
# Target (README, "Streaming on loopback"): every foveated profile (F0-F3) at >= 27 frames/s (the
# server's 30 Hz clock, with a 10 % margin for a shared machine) with motion-to-photon p50 <= 50 ms;
# FREF is reported, not judged. The verdict line is "bench_stream: PASS" or "bench_stream: FAIL (...)";
# exit status 0 either way once the runs completed (a busy machine misses the target, the code may not).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BUILD_DIR:-$ROOT/build}/bin
MAP=$ROOT/../shared/data/pcl/office1.pcd
SCENE=""
SCENE_FRAMES=0
TILES=1
PROFILES="F2"
OPERATORS="1 4"
DURATION=10
PORT=47900
OUTDIR=$ROOT/results
EXTRA=()
while [[ $# -gt 0 ]]; do
  case $1 in
    --map) MAP=$2; shift 2 ;;
    --tiles) TILES=$2; shift 2 ;;
    --scene) SCENE=$2; shift 2 ;;
    --scene-frames) SCENE_FRAMES=$2; shift 2 ;;
    --profiles) PROFILES=$2; shift 2 ;;
    --operators) OPERATORS=$2; shift 2 ;;
    --duration) DURATION=$2; shift 2 ;;
    --port) PORT=$2; shift 2 ;;
    --out) OUTDIR=$2; shift 2 ;;
    --set) EXTRA+=(--set "$2"); shift 2 ;;
    *) echo "bench_stream: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ -x $BIN/remote_server ]] || "$ROOT/scripts/setup.sh"
OUT=$OUTDIR/stream_bench
mkdir -p "$OUT"
LEVEL=warn
CONFIG=$ROOT/config/server.yaml
if [[ -n $SCENE ]]; then
  SRC_ARGS=(--source synthetic --scene "$SCENE"); MAP="synthetic:$SCENE (fused live)"
  if [[ $SCENE_FRAMES -gt 0 ]]; then
    # The source: section is read from the config file only (--set does not reach it): a copy with
    # the sequence length, and the profiles from the source tree.
    sed "s/^    frames: 0 /    frames: $SCENE_FRAMES /" "$ROOT/config/server.yaml" >"$OUT/server.yaml"
    grep -q "^    frames: $SCENE_FRAMES " "$OUT/server.yaml" || { echo "bench_stream: cannot set source.synthetic.frames" >&2; exit 1; }
    CONFIG=$OUT/server.yaml
    SRC_ARGS+=(--set "pipeline.profiles_dir=$ROOT/config/profiles" --set pipeline.progress_interval_s=2)
    MAP="synthetic:$SCENE (fused live, $SCENE_FRAMES frames)"; LEVEL=info
  fi
else
  if [[ $TILES != 1 ]]; then
    "$BIN/fovea_tile_map" "$MAP" "$TILES" "$OUT/map_${TILES}x${TILES}.pcd" >&2
    MAP=$OUT/map_${TILES}x${TILES}.pcd
  fi
  SRC_ARGS=(--map "$MAP")
fi
"$BIN/remote_server" --config "$CONFIG" "${SRC_ARGS[@]}" --port "$PORT" --log-level $LEVEL \
  --set server.listen_address=127.0.0.1 "${EXTRA[@]}" >"$OUT/server.log" 2>&1 &
SRV=$!
trap 'kill $SRV 2>/dev/null; wait $SRV 2>/dev/null || true' EXIT
# A large map (--tiles 4: 4 M points, its ray caster, with lod its octree) takes seconds to load.
for _ in $(seq 1200); do (exec 3<>/dev/tcp/127.0.0.1/$PORT) 2>/dev/null && break; kill -0 $SRV 2>/dev/null || break; sleep 0.1; done
kill -0 $SRV 2>/dev/null || { echo "bench_stream: remote_server did not start: $(tail -2 "$OUT/server.log")" >&2; exit 1; }
if [[ $SCENE_FRAMES -gt 0 ]]; then
  echo "bench_stream: fusing $SCENE_FRAMES frames of the synthetic $SCENE into the live map; the runs start when it is complete" >&2
  shown=0
  until grep -q "source ended" "$OUT/server.log"; do
    kill -0 $SRV 2>/dev/null || { echo "bench_stream: remote_server exited: $(tail -2 "$OUT/server.log")" >&2; exit 1; }
    n=$(grep -c "map: live" "$OUT/server.log" || true)
    if [[ $n -ge $((shown + 5)) || ($shown -eq 0 && $n -gt 0) ]]; then  # every 10 s
      grep "map: live" "$OUT/server.log" | tail -n 1 | sed 's/.*map: /bench_stream:   map: /' >&2; shown=$n
    fi
    sleep 0.5
  done
  grep "source ended" "$OUT/server.log" | head -n 1 | sed 's/.*map: /bench_stream:   map: /' >&2
fi
runs=$(( $(wc -w <<<"$PROFILES") * $(wc -w <<<"$OPERATORS") )) run=0
for p in $PROFILES; do
  for n in $OPERATORS; do
    run=$((run + 1))
    echo "bench_stream: run $run/$runs: $p, $n operator(s), ${DURATION} s" >&2
    pids=()
    for i in $(seq "$n"); do
      "$BIN/operator_client" --server "127.0.0.1:$PORT" --profile "$p" --duration "$DURATION" --name "op$i" \
        --set operator.gaze_seed="$i" --stats-out "$OUT/${p}_n${n}_op$i.jsonl" --log-level warn &
      pids+=($!)
    done
    for pid in "${pids[@]}"; do wait "$pid" || echo "bench_stream: an operator_client of $p x $n exited $?" >&2; done
  done
done
python3 - "$OUT" "$PROFILES" "$OPERATORS" "$MAP" <<'PY'
import json, sys, glob, os
out, profiles, operators, mapfile = sys.argv[1], sys.argv[2].split(), sys.argv[3].split(), sys.argv[4]
rows, misses = [], []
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
            if p != "FREF" and not (r["fps"] >= 27 and r["m2p_p50_ms"] <= 50):
                misses.append("%s x%d op%d %.1f fps, m2p p50 %.1f ms" % (p, r["operators"], r["operator"], r["fps"], r["m2p_p50_ms"]))
print("columns: fps = frames/s received; points = mean points a frame; MB/s = received; m2p = motion-to-photon (gaze\n"
      "sample sent -> the frame cut for it ready on the client), c2r = capture-to-ready (map snapshot taken on the server\n"
      "-> frame ready; clock offset corrected; on a map that no longer changes it is the age of its newest data), p50/p99\n"
      "in ms; drops = frames the sync buffer gave up on.")
judged = [r for r in rows if r["profile"] != "FREF"]
if not rows:
    print("bench_stream: FAIL (no results)")
elif not judged:
    print("bench_stream: no verdict (only FREF run; the target is for F0-F3)")
elif misses:
    print("bench_stream: FAIL (target >= 27 fps and m2p p50 <= 50 ms for F0-F3; missed by %s)" % "; ".join(misses))
else:
    print("bench_stream: PASS (%d foveated runs, each >= 27 fps with m2p p50 <= 50 ms)" % len(judged))
json.dump({"map": mapfile, "rows": rows}, open(os.path.join(os.path.dirname(out), "stream_bench.json"), "w"), indent=1)
print("bench_stream: results in %s (stream_bench.json, stream_bench/*.jsonl)" % os.path.dirname(out))
PY

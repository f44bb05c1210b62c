#!/usr/bin/env bash
# Streaming benchmark on loopback: a remote_server with a static map and N operator_clients per
# profile, each with the scripted gaze; prints each operator's frame rate, bandwidth and latency,
# a verdict against the streaming target, and writes OUT/stream_bench.json (+ per-run JSON lines).
#   scripts/bench_stream.sh [--map FILE [--tiles N] | --scene living_room|office|balloon [--scene-frames N]] [--profiles "F0 F1 F2 F3 FREF"]
#                           [--operators "1 4"] [--duration S] [--port P] [--out DIR] [--set key=value] [--tls off|on|both]
#                           [--server-cpus LIST --client-cpus LIST] [--gaze-seed N]
# --tls on: both daemons over TLS 1.3 with mutual authentication (certificates made by
# scripts/make_certs.sh in OUT/certs); --tls both: a plain and a TLS server side by side (ports P and
# P+100), each run made once plain and once over TLS, one after the other, so that one benchmark
# compares them on the same machine at the same time. Every row also gives the server's and the
# client's CPU time per frame (ms; the server's is its whole process over the run / frames of the run).
# --tiles N streams a larger map made of N x N copies of the map (fovea_tile_map; office1 4 x 4 =
# 4.1 M points), written to OUT/map_NxN.pcd.
# --scene streams the live surfel map fused from the synthetic RGB-D scene instead of a static map;
# with --scene-frames N the scene ends after N frames and the runs start once the server says the
# map is complete (its progress lines are shown meanwhile), so that every profile streams the same map.
# --server-cpus / --client-cpus (taskset CPU lists, e.g. 0 and 1) pin the server and the clients to
# separate cores, so that the server's capacity is measured with the clients on cores of their own
# (a second machine's worth, as far as this one has them). After the table, a line per run gives the
# server's capacity: its CPU per operator-frame and the operators it serves at 29 fps per core.
# --gaze-seed N gives every operator the scripted gaze of seed N (by default operator i has seed i):
# operators looking at the same place, which is what a server can share between them.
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
TLS=off
SERVER_CPUS=""
CLIENT_CPUS=""
GAZE_SEED=""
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
    --tls) TLS=$2; shift 2 ;;
    --server-cpus) SERVER_CPUS=$2; shift 2 ;;
    --client-cpus) CLIENT_CPUS=$2; shift 2 ;;
    --gaze-seed) GAZE_SEED=$2; shift 2 ;;
    *) echo "bench_stream: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ -z $GAZE_SEED || $GAZE_SEED =~ ^[0-9]+$ ]] || { echo "bench_stream: --gaze-seed $GAZE_SEED: a non-negative integer" >&2; exit 2; }
[[ $TLS == off || $TLS == on || $TLS == both ]] || { echo "bench_stream: --tls $TLS: off, on or both" >&2; exit 2; }
SERVER_PIN=() CLIENT_PIN=()
for spec in "server:$SERVER_CPUS" "client:$CLIENT_CPUS"; do
  who=${spec%%:*} cpus=${spec#*:}
  [[ -z $cpus ]] && continue
  taskset -c "$cpus" true 2>/dev/null || { echo "bench_stream: --$who-cpus $cpus: not a CPU list taskset accepts on this machine ($(nproc) CPUs)" >&2; exit 2; }
  if [[ $who == server ]]; then SERVER_PIN=(taskset -c "$cpus"); else CLIENT_PIN=(taskset -c "$cpus"); fi
done
[[ -x $BIN/remote_server ]] || "$ROOT/scripts/setup.sh"
OUT=$OUTDIR/stream_bench
mkdir -p "$OUT"
rm -f "$OUT"/*.jsonl "$OUT"/*.cpu
SERVER_TLS=() CLIENT_TLS=()
if [[ $TLS != off ]]; then
  rm -rf "$OUT/certs"
  "$ROOT/scripts/make_certs.sh" "$OUT/certs" 127.0.0.1 >/dev/null
  C=$OUT/certs
  SERVER_TLS=(--set "tls.ca_file=$C/ca.pem" --set "tls.cert_file=$C/server.pem" --set "tls.key_file=$C/server.key"
              --set "tls.allowed_operators=[operator]")
  CLIENT_TLS=(--set "tls.ca_file=$C/ca.pem" --set "tls.cert_file=$C/operator.pem" --set "tls.key_file=$C/operator.key")
fi
case $TLS in
  off) MODES="plain" ;;
  on) MODES="tls" ;;
  both) MODES="plain tls" ;;
esac
LEVEL=warn
CONFIG=$ROOT/config/server.yaml
if [[ -n $SCENE ]]; then
  SRC_ARGS=(--source synthetic --scene "$SCENE"); MAP="synthetic:$SCENE (fused live)"
  if [[ $SCENE_FRAMES -gt 0 ]]; then
    # The source: section is read from the config file only (--set does not reach it): a copy with
    # the sequence length, unpaced (a paced source drops the frames due while fusion is busy: every
    # frame is fused instead, as fast as it can), and the profiles from the source tree.
    sed -e "s/^    frames: 0 /    frames: $SCENE_FRAMES /" -e "s/^  realtime: true /  realtime: false /" "$ROOT/config/server.yaml" >"$OUT/server.yaml"
    grep -q "^    frames: $SCENE_FRAMES " "$OUT/server.yaml" || { echo "bench_stream: cannot set source.synthetic.frames" >&2; exit 1; }
    grep -q "^  realtime: false " "$OUT/server.yaml" || { echo "bench_stream: cannot set source.realtime" >&2; exit 1; }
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
# One server per mode: plain on PORT, TLS on PORT (--tls on) or PORT+100 (--tls both).
declare -A SRV_PID SRV_PORT SRV_LOG
start_server() {  # MODE PORT
  local mode=$1 port=$2 tls_args=()
  [[ $mode == tls ]] && tls_args=("${SERVER_TLS[@]}")
  SRV_PORT[$mode]=$port SRV_LOG[$mode]=$OUT/server_$mode.log
  "${SERVER_PIN[@]}" "$BIN/remote_server" --config "$CONFIG" "${SRC_ARGS[@]}" --port "$port" --log-level $LEVEL \
    --set server.listen_address=127.0.0.1 "${tls_args[@]}" "${EXTRA[@]}" >"${SRV_LOG[$mode]}" 2>&1 &
  SRV_PID[$mode]=$!
}
stop_servers() { for p in "${SRV_PID[@]}"; do kill "$p" 2>/dev/null; wait "$p" 2>/dev/null; done; return 0; }
trap stop_servers EXIT
port=$PORT
for mode in $MODES; do start_server "$mode" "$port"; port=$((port + 100)); done
for mode in $MODES; do
  # A large map (--tiles 4: 4 M points, its ray caster, with lod its octree) takes seconds to load.
  for _ in $(seq 1200); do
    (exec 3<>/dev/tcp/127.0.0.1/${SRV_PORT[$mode]}) 2>/dev/null && break
    kill -0 "${SRV_PID[$mode]}" 2>/dev/null || break; sleep 0.1
  done
  kill -0 "${SRV_PID[$mode]}" 2>/dev/null ||
    { echo "bench_stream: remote_server ($mode) did not start: $(tail -2 "${SRV_LOG[$mode]}")" >&2; exit 1; }
done
SRV=${SRV_PID[${MODES%% *}]}
cp "${SRV_LOG[${MODES%% *}]}" "$OUT/server.log" 2>/dev/null || true
cpu_ticks() { awk '{print $14 + $15}' "/proc/$1/stat"; }
if [[ $SCENE_FRAMES -gt 0 ]]; then
  echo "bench_stream: fusing $SCENE_FRAMES frames of the synthetic $SCENE into the live map; the runs start when it is complete" >&2
  shown=0
  for mode in $MODES; do
  until grep -q "source ended" "${SRV_LOG[$mode]}"; do
    kill -0 "${SRV_PID[$mode]}" 2>/dev/null || { echo "bench_stream: remote_server exited: $(tail -2 "${SRV_LOG[$mode]}")" >&2; exit 1; }
    n=$(grep -c "map: live" "${SRV_LOG[$mode]}" || true)
    if [[ $n -ge $((shown + 5)) || ($shown -eq 0 && $n -gt 0) ]]; then  # every 10 s
      grep "map: live" "${SRV_LOG[$mode]}" | tail -n 1 | sed 's/.*map: /bench_stream:   map: /' >&2; shown=$n
    fi
    sleep 0.5
  done
  grep "source ended" "${SRV_LOG[$mode]}" | head -n 1 | sed 's/.*map: /bench_stream:   map: /' >&2
  done
fi
runs=$(( $(wc -w <<<"$PROFILES") * $(wc -w <<<"$OPERATORS") * $(wc -w <<<"$MODES") )) run=0
TICK=$(getconf CLK_TCK)
for p in $PROFILES; do
  for n in $OPERATORS; do
    for mode in $MODES; do
      run=$((run + 1))
      tag=${p}_n${n}; [[ $TLS == both ]] && tag=${tag}_$mode
      echo "bench_stream: run $run/$runs: $p, $n operator(s), ${DURATION} s$([[ $mode == tls ]] && echo ", TLS")" >&2
      client_tls=()
      [[ $mode == tls ]] && client_tls=("${CLIENT_TLS[@]}")
      srv_before=$(cpu_ticks "${SRV_PID[$mode]}")
      pids=()
      for i in $(seq "$n"); do
        # The client's own CPU time (user + system) from bash's time, into OUT/TAG_opI.cpu.
        ( TIMEFORMAT='%U %S'
          { time "${CLIENT_PIN[@]}" "$BIN/operator_client" --server "127.0.0.1:${SRV_PORT[$mode]}" --profile "$p" --duration "$DURATION" \
              --name "op$i" --set operator.gaze_seed="${GAZE_SEED:-$i}" --stats-out "$OUT/${tag}_op$i.jsonl" --log-level warn \
              "${client_tls[@]}" 2>>"$OUT/client.log"; } 2>"$OUT/${tag}_op$i.cpu" ) &
        pids+=($!)
      done
      for pid in "${pids[@]}"; do wait "$pid" || echo "bench_stream: an operator_client of $p x $n exited $?" >&2; done
      srv_after=$(cpu_ticks "${SRV_PID[$mode]}")
      echo "$(( srv_after - srv_before )) $TICK" >"$OUT/${tag}.srvcpu"
    done
  done
done
python3 - "$OUT" "$PROFILES" "$OPERATORS" "$MAP" "$MODES" "$TLS" "$SERVER_CPUS" <<'PY'
import json, sys, glob, os
out, profiles, operators, mapfile, modes, tls = sys.argv[1], sys.argv[2].split(), sys.argv[3].split(), sys.argv[4], sys.argv[5].split(), sys.argv[6]
server_cpus = sys.argv[7]
rows, misses = [], []
# The tls column only with --tls on/both: without it the rows keep their layout (prof ops op fps ...).
tls_col = (lambda v: "%-5s " % v) if tls != "off" else (lambda v: "")
print(("%-5s " + tls_col("tls") + "%3s %4s %7s %9s %10s %9s %9s %9s %9s %7s %9s %9s") % ("prof", "ops", "op", "fps", "points", "MB/s",
      "m2p_p50", "m2p_p99", "c2r_p50", "c2r_p99", "drops", "srv_cpu/f", "cli_cpu/f"))
for p in profiles:
  for n in operators:
    for mode in modes:
        tag = "%s_n%s" % (p, n) + ("_" + mode if tls == "both" else "")
        summaries = {}
        for f in sorted(glob.glob(os.path.join(out, tag + "_op*.jsonl"))):
            summaries[f] = json.loads(open(f).read().strip().splitlines()[-1])
        run_frames = sum(s["frames"] for s in summaries.values())
        try:
            ticks, hz = open(os.path.join(out, tag + ".srvcpu")).read().split()
            srv_cpu_ms = 1000.0 * int(ticks) / int(hz)
        except (OSError, ValueError):
            srv_cpu_ms = float("nan")
        for f, s in summaries.items():
            op = f.rsplit("_op", 1)[1].split(".")[0]
            try:
                user, system = open(f[:-len(".jsonl")] + ".cpu").read().split()[-2:]
                cli_cpu_ms = 1000.0 * (float(user) + float(system))
            except (OSError, ValueError):
                cli_cpu_ms = float("nan")
            g = lambda k, q: s[k][q] if s[k][q] is not None else float("nan")
            per = lambda ms, frames: ms / frames if frames else float("nan")
            rows.append({"profile": p, "tls": mode == "tls", "operators": int(n), "operator": int(op), "fps": s["fps"],
                         "points_per_frame": s["mean_points_per_frame"], "bandwidth_MBps": s["bandwidth_MBps"],
                         "m2p_p50_ms": g("motion_to_photon_ms", "p50"), "m2p_p99_ms": g("motion_to_photon_ms", "p99"),
                         "c2r_p50_ms": g("capture_to_ready_ms", "p50"), "c2r_p99_ms": g("capture_to_ready_ms", "p99"),
                         "dropped_frames": s["dropped_frames"],
                         "server_cpu_ms_per_frame": per(srv_cpu_ms, run_frames),
                         "client_cpu_ms_per_frame": per(cli_cpu_ms, s["frames"])})
            r = rows[-1]
            print(("%-5s " + tls_col("on" if r["tls"] else "off") + "%3d %4d %7.1f %9.0f %10.2f %9.1f %9.1f %9.1f %9.1f %7d %9.2f %9.2f") % (p,
                  r["operators"], r["operator"], r["fps"], r["points_per_frame"], r["bandwidth_MBps"], r["m2p_p50_ms"], r["m2p_p99_ms"],
                  r["c2r_p50_ms"], r["c2r_p99_ms"], r["dropped_frames"], r["server_cpu_ms_per_frame"], r["client_cpu_ms_per_frame"]))
            if p != "FREF" and not (r["fps"] >= 27 and r["m2p_p50_ms"] <= 50):
                misses.append("%s%s x%d op%d %.1f fps, m2p p50 %.1f ms" % (p, " TLS" if r["tls"] else "", r["operators"], r["operator"],
                              r["fps"], r["m2p_p50_ms"]))
print("columns: fps = frames/s received; points = mean points a frame; MB/s = received; m2p = motion-to-photon (gaze\n"
      "sample sent -> the frame cut for it ready on the client), c2r = capture-to-ready (map snapshot taken on the server\n"
      "-> frame ready; clock offset corrected; on a map that no longer changes it is the age of its newest data), p50/p99\n"
      "in ms; drops = frames the sync buffer gave up on; tls = the run over TLS (--tls); srv_cpu/f = the server's CPU time over the run / the frames\n"
      "all its operators received, cli_cpu/f = that client's CPU time / its frames (ms).")
# Capacity: the server's CPU time over a run / the frames its operators received, and how many
# operators that CPU serves at 29 frames/s on one core (1000 ms/s / 29 / ms a frame).
runs = {}
for r in rows:
    runs.setdefault((r["profile"], r["tls"], r["operators"]), []).append(r)
for (p, t, n), rs in runs.items():
    ms = rs[0]["server_cpu_ms_per_frame"]
    fps = sum(r["fps"] for r in rs)
    if ms == ms and ms > 0:
        print("capacity: %s%s x%d: %.1f frames/s in all, %.2f ms of server CPU an operator-frame -> %.1f operators at 29 fps per server core%s" % (
              p, " TLS" if t else "", n, fps, ms, 1000.0 / 29 / ms, " (server on CPUs %s)" % server_cpus if server_cpus else ""))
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

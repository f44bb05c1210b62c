#!/usr/bin/env bash
# Rate control benchmark (docs/RATE.md): remote_server with the office1 map and one operator_client
# with the scripted gaze, stream.rate_control off and auto one after the other under each condition
# (the same machine state for both), on loopback and on links emulated by scripts/netlink.sh.
#   scripts/bench_rate.sh [--seconds S] [--profiles "F2 F3"] [--conditions "loopback 20:20:0.1 10:20:0.1"]
#   scripts/bench_rate.sh --change "100 10 100" [--phase-seconds 6] [--delay-ms 20] [--loss-pct 0.1] [--profiles F2]
# --server-set KEY=VALUE (repeatable) passes a setting to every remote_server run, --client-set to
# every operator_client run; --modes "auto"
# runs only those values of stream.rate_control; --bin DIR takes remote_server and operator_client
# from DIR (another build, to alternate with this one) and --config FILE the server's configuration
# (default config/server.yaml), --server-log LEVEL its log level (default warn; debug logs
# every change of level with the estimate and the probe's state, in the run's .srv.log); --link NAME names the netlink.sh link
# (default benchrate; two benchmarks at once need two names, and two --port ranges).
# A condition is `loopback` or RATE_MBIT:DELAY_MS:LOSS_PCT. Links need root. Prints one line per
# run: fps (while frames flow), complete share, bytes per frame, MB/s, motion-to-photon p50/p99,
# the mean quality level and the regions sent as "unchanged".
# --change: two auto runs per profile (the operator's dispersion measure off, then on; --dispersion "true" runs only one) on one link re-shaped to each rate in turn (netlink.sh rate),
# statistics every 0.2 s; per phase, from the change: until when the operator was disturbed (the
# last 0.2 s with fewer than half of its frames complete), when the level was first 0, the settled
# level (the phase's last second), the complete share and the longest time between two frames.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BUILD_DIR:-$ROOT/build}/bin
MAP=$ROOT/../shared/data/pcl/office1.pcd
CONFIG=$ROOT/config/server.yaml SERVER_LOG=warn
SECONDS_RUN=12
PROFILES="F2 F3"
CONDITIONS="loopback 20:20:0.1 10:20:0.1"
PORT=21500
LINK=benchrate MODES="off auto" DISPERSION="false true" CHANGE="" PHASE_S=6 DELAY_MS=20 LOSS_PCT=0.1 SERVER_SET=() CLIENT_SET=()
while [[ $# -gt 0 ]]; do
  case $1 in
    --server-set) SERVER_SET+=(--set "$2"); shift 2 ;;
    --client-set) CLIENT_SET+=(--set "$2"); shift 2 ;;
    --modes) MODES=$2; shift 2 ;;
    --change) CHANGE=$2; shift 2 ;;
    --dispersion) DISPERSION=$2; shift 2 ;;
    --phase-seconds) PHASE_S=$2; shift 2 ;;
    --delay-ms) DELAY_MS=$2; shift 2 ;;
    --loss-pct) LOSS_PCT=$2; shift 2 ;;
    --seconds) SECONDS_RUN=$2; shift 2 ;;
    --profiles) PROFILES=$2; shift 2 ;;
    --conditions) CONDITIONS=$2; shift 2 ;;
    --port) PORT=$2; shift 2 ;;
    --bin) BIN=$2; shift 2 ;;
    --config) CONFIG=$2; shift 2 ;;
    --server-log) SERVER_LOG=$2; shift 2 ;;
    --link) LINK=$2; shift 2 ;;
    *) echo "bench_rate: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ -x $BIN/remote_server && -x $BIN/operator_client ]] || { echo "bench_rate: build remote_server and operator_client first" >&2; exit 2; }
OUT=$(mktemp -d /tmp/bench_rate.XXXXXX)
cleanup() { [[ $(id -u) -eq 0 ]] && "$ROOT/scripts/netlink.sh" down $LINK >/dev/null 2>&1 || true; }
trap cleanup EXIT

run_one() {  # condition mode profile port
  local cond=$1 mode=$2 prof=$3 port=$4 pre_s=() pre_c=() ip=127.0.0.1 listen=()
  if [[ $cond != loopback ]]; then
    pre_s=(ip netns exec ${LINK}_s) pre_c=(ip netns exec ${LINK}_c) ip=$S_IP
    listen=(--set server.listen_address=0.0.0.0 --set server.allow_unauthenticated_remote=true)
  fi
  local tag=$OUT/${cond//[:.]/_}_${mode}_$prof
  "${pre_s[@]}" "$BIN/remote_server" --config "$CONFIG" --map "$MAP" --port "$port" "${listen[@]}" \
    --set stream.rate_control=$mode "${SERVER_SET[@]}" --log-level "$SERVER_LOG" >"$tag.srv.log" 2>&1 &
  local sp=$!
  sleep 3
  "${pre_c[@]}" timeout $((SECONDS_RUN + 30)) "$BIN/operator_client" --server "$ip:$port" --profile "$prof" --gaze scripted \
    --duration "$SECONDS_RUN" "${CLIENT_SET[@]}" --stats-out "$tag.json" --log-level warn >"$tag.cli.log" 2>&1 || true
  kill $sp 2>/dev/null || true
  wait $sp 2>/dev/null || true
  python3 - "$tag.json" "$cond" "$mode" "$prof" <<'PY'
import json, sys
path, cond, mode, prof = sys.argv[1:]
try:
    s = json.loads(open(path).read().strip().splitlines()[-1])
except Exception as e:
    print(f"| {cond} | {prof} | {mode} | no frames ({e}) |"); sys.exit(0)
m = s["motion_to_photon_ms"]; fps = s.get("streaming_fps") or s["fps"]
print(f"| {cond} | {prof} | {mode} | {fps:.1f} | {100*s['complete_share']:.0f} % | {s['bytes_per_frame']:.0f} | "
      f"{s['bytes_per_frame']*fps/1e6:.2f} | {m['p50']:.0f} / {m['p99']:.0f} | {s['mean_quality_level']:.2f} | {s['regions_reused']} |")
PY
}

if [[ -n $CHANGE ]]; then
  [[ $(id -u) -eq 0 ]] || { echo "bench_rate: --change needs root (netlink.sh)" >&2; exit 2; }
  read -r -a rates <<<"$CHANGE"
  echo "| profile | dispersion | phase | Mbit/s | disturbed until s | level 0 after s | settled level | complete | longest stall ms |"
  echo "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
  for prof in $PROFILES; do
   for disp in $DISPERSION; do
    eval "$("$ROOT/scripts/netlink.sh" up $LINK "${rates[0]}" "$DELAY_MS" "$LOSS_PCT" | sed 's/ MODE=.*//')"
    tag=$OUT/change_${prof}_$disp
    ip netns exec ${LINK}_s "$BIN/remote_server" --config "$CONFIG" --map "$MAP" --port "$PORT" \
      --set server.listen_address=0.0.0.0 --set server.allow_unauthenticated_remote=true \
      --set stream.rate_control=auto "${SERVER_SET[@]}" --log-level "$SERVER_LOG" >"$tag.srv.log" 2>&1 &
    sp=$!
    sleep 3
    total=$(( ${#rates[@]} * PHASE_S + 2 ))
    python3 -c 'import time; print(time.monotonic())' >"$tag.phases"  # the client's start
    ip netns exec ${LINK}_c timeout $((total + 30)) "$BIN/operator_client" --server "$S_IP:$PORT" --profile "$prof" \
      --gaze scripted --duration "$total" --set output.stats_interval_s=0.2 --set stream.dispersion_feedback=$disp --stats-out "$tag.json" --log-level warn \
      >"$tag.cli.log" 2>&1 &
    cp=$!
    sleep 2  # connected and streaming at the first rate
    for r in "${rates[@]}"; do
      "$ROOT/scripts/netlink.sh" rate $LINK "$r"
      python3 -c 'import time; print(time.monotonic())' >>"$tag.phases"
      sleep "$PHASE_S"
    done
    wait $cp 2>/dev/null || true
    kill $sp 2>/dev/null || true
    wait $sp 2>/dev/null || true
    "$ROOT/scripts/netlink.sh" down $LINK >/dev/null
    python3 - "$tag.json" "$tag.phases" "$prof" "$CHANGE" "$disp" <<'PY'
import json, sys
path, phases_path, prof, change, disp = sys.argv[1:]
prof = f"{prof} | {'on' if disp == 'true' else 'off'}"
rates = change.split()
lines = [json.loads(l) for l in open(path) if l.strip()]
lines = [l for l in lines if not l.get("summary")]
# The client's t_s counts from its start (the first time in the phases file, monotonic clock), then
# come the times the link was re-shaped.
ts = [float(x) for x in open(phases_path).read().split()]
start, changes = ts[0], ts[1:]
for i, r in enumerate(rates):
    t0 = changes[i] - start
    t1 = changes[i + 1] - start if i + 1 < len(changes) else 1e9
    ph = [l for l in lines if t0 <= l["t_s"] < t1]
    if not ph:
        print(f"| {prof} | {i} | {r} | no statistics | | | |"); continue
    last = [l for l in ph if l["t_s"] >= ph[-1]["t_s"] - 1.0]
    settled = round(sum(l["quality_level"] for l in last) / len(last))
    # Disturbed: the last 0.2 s line of the phase with fewer than half of its frames complete.
    bad = [l["t_s"] - t0 for l in ph if l["frames"] and l["complete_frames"] < 0.5 * l["frames"]]
    level0 = next((l["t_s"] - t0 for l in ph if l["quality_level"] == 0), None)
    frames = sum(l["frames"] for l in ph); complete = sum(l["complete_frames"] for l in ph)
    stall = max(l.get("max_frame_gap_ms", 0) for l in ph)
    f = lambda v: "–" if v is None else f"{v:.1f}"
    print(f"| {prof} | {i} | {r} | {f(bad[-1] if bad else 0.0)} | {f(level0)} | {settled} | {100*complete/max(1,frames):.0f} % | {stall:.0f} |")
PY
    PORT=$((PORT + 10))
   done
  done
  echo "runs in $OUT"
  exit 0
fi

echo "| condition | profile | rate_control | fps | complete | B/frame | MB/s | m2p p50 / p99 ms | mean level | regions reused |"
echo "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
for cond in $CONDITIONS; do
  if [[ $cond != loopback ]]; then
    IFS=: read -r rate delay loss <<<"$cond"
    eval "$("$ROOT/scripts/netlink.sh" up $LINK "$rate" "$delay" "$loss" | sed 's/ MODE=.*//')"
  fi
  for prof in $PROFILES; do
    for mode in $MODES; do
      run_one "$cond" $mode "$prof" $PORT
      PORT=$((PORT + 10))
    done
  done
  [[ $cond != loopback ]] && "$ROOT/scripts/netlink.sh" down $LINK >/dev/null
done
echo "runs in $OUT"

#!/usr/bin/env bash
# Rate control benchmark (docs/RATE.md): remote_server with the office1 map and one operator_client
# with the scripted gaze, stream.rate_control off and auto one after the other under each condition
# (the same machine state for both), on loopback and on links emulated by scripts/netlink.sh.
#   scripts/bench_rate.sh [--seconds S] [--profiles "F2 F3"] [--conditions "loopback 20:20:0.1 10:20:0.1"]
# A condition is `loopback` or RATE_MBIT:DELAY_MS:LOSS_PCT. Links need root. Prints one line per
# run: fps (while frames flow), complete share, bytes per frame, MB/s, motion-to-photon p50/p99,
# the mean quality level and the regions sent as "unchanged".
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BUILD_DIR:-$ROOT/build}/bin
MAP=$ROOT/../shared/data/pcl/office1.pcd
SECONDS_RUN=12
PROFILES="F2 F3"
CONDITIONS="loopback 20:20:0.1 10:20:0.1"
PORT=21500
while [[ $# -gt 0 ]]; do
  case $1 in
    --seconds) SECONDS_RUN=$2; shift 2 ;;
    --profiles) PROFILES=$2; shift 2 ;;
    --conditions) CONDITIONS=$2; shift 2 ;;
    --port) PORT=$2; shift 2 ;;
    *) echo "bench_rate: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ -x $BIN/remote_server && -x $BIN/operator_client ]] || { echo "bench_rate: build remote_server and operator_client first" >&2; exit 2; }
OUT=$(mktemp -d /tmp/bench_rate.XXXXXX)
LINK=benchrate
cleanup() { [[ $(id -u) -eq 0 ]] && "$ROOT/scripts/netlink.sh" down $LINK >/dev/null 2>&1 || true; }
trap cleanup EXIT

run_one() {  # condition mode profile port
  local cond=$1 mode=$2 prof=$3 port=$4 pre_s=() pre_c=() ip=127.0.0.1 listen=()
  if [[ $cond != loopback ]]; then
    pre_s=(ip netns exec ${LINK}_s) pre_c=(ip netns exec ${LINK}_c) ip=$S_IP
    listen=(--set server.listen_address=0.0.0.0 --set server.allow_unauthenticated_remote=true)
  fi
  local tag=$OUT/${cond//[:.]/_}_${mode}_$prof
  "${pre_s[@]}" "$BIN/remote_server" --config "$ROOT/config/server.yaml" --map "$MAP" --port "$port" "${listen[@]}" \
    --set stream.rate_control=$mode --log-level warn >"$tag.srv.log" 2>&1 &
  local sp=$!
  sleep 3
  "${pre_c[@]}" timeout $((SECONDS_RUN + 30)) "$BIN/operator_client" --server "$ip:$port" --profile "$prof" --gaze scripted \
    --duration "$SECONDS_RUN" --stats-out "$tag.json" --log-level warn >"$tag.cli.log" 2>&1 || true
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

echo "| condition | profile | rate_control | fps | complete | B/frame | MB/s | m2p p50 / p99 ms | mean level | regions reused |"
echo "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
for cond in $CONDITIONS; do
  if [[ $cond != loopback ]]; then
    IFS=: read -r rate delay loss <<<"$cond"
    eval "$("$ROOT/scripts/netlink.sh" up $LINK "$rate" "$delay" "$loss" | sed 's/ MODE=.*//')"
  fi
  for prof in $PROFILES; do
    for mode in off auto; do
      run_one "$cond" $mode "$prof" $PORT
      PORT=$((PORT + 10))
    done
  done
  [[ $cond != loopback ]] && "$ROOT/scripts/netlink.sh" down $LINK >/dev/null
done
echo "runs in $OUT"

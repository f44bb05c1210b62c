#!/usr/bin/env bash
# The main job: starts remote_server and operator_client on loopback; the server renders the
# synthetic living room, fuses it into a live surfel map and streams it, foveated around a scripted
# gaze, to one operator per profile in turn; the statistics are printed side by side.
# The scene is fused for --fuse-frames frames first (the server's progress lines show it) and the
# profiles are compared once the map is complete, so that every row streams the same map.
#   scripts/demo.sh [--scene living_room|office|balloon | --map FILE] [--fuse-frames N] [--seconds S per profile]
#                   [--profiles "F0 F1 F2 F3 FREF"] [--port P] [--out DIR]
# Writes the runs' JSON lines and the server log to --out (default: a new directory under /tmp), and
# says where. (scripts/demo_oneshot.sh runs the offline one-shot mode with PSNRs instead.)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
SOURCE=(--scene living_room)
FUSE_FRAMES=90
SECONDS_PER=4
PROFILES="F0 F1 F2 F3 FREF"
PORT=47900
OUT=""
while [[ $# -gt 0 ]]; do
  [[ $# -ge 2 ]] || { echo "demo: $1 needs a value" >&2; exit 2; }
  case $1 in
    --map) [[ -f $2 ]] || { echo "demo: map $2 not found" >&2; exit 2; }; SOURCE=(--map "$2"); shift 2 ;;
    --scene) SOURCE=(--scene "$2"); shift 2 ;;
    --fuse-frames) FUSE_FRAMES=$2; shift 2 ;;
    --seconds) SECONDS_PER=$2; shift 2 ;;
    --profiles) PROFILES=$2; shift 2 ;;
    --port) PORT=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    *) echo "demo: unknown option $1 (see the header of scripts/demo.sh)" >&2; exit 2 ;;
  esac
done
[[ $PORT =~ ^[0-9]+$ && $PORT -ge 1 && $PORT -le 65500 ]] || { echo "demo: --port must be in 1..65500, got '$PORT'" >&2; exit 2; }
[[ -n $OUT ]] || OUT=$(mktemp -d "${TMPDIR:-/tmp}/fovea-demo.XXXXXX")
mkdir -p "$OUT"
echo "demo: writing to $OUT; control port $PORT (region streams on the ports above)"
[[ ${SOURCE[0]} == --scene ]] && SOURCE+=(--scene-frames "$FUSE_FRAMES")
"$ROOT/scripts/bench_stream.sh" "${SOURCE[@]}" --profiles "$PROFILES" --operators 1 --duration "$SECONDS_PER" \
  --port "$PORT" --out "$OUT"
cat <<NEXT
demo: next —
  scripts/demo_oneshot.sh                 the same profiles offline, with PSNRs (quality against the full map)
  scripts/bench_stream.sh --operators "1 4" --profiles "F2 FREF"   several operators at once
  scripts/pick_and_place.sh               the teleoperation trial: the robot driven over the stream (~2 min)
  build/bin/operator_client --viewer      see it (with a remote_server running: README, "Running the two daemons")
NEXT

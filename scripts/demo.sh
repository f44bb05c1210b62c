#!/usr/bin/env bash
# The main job: starts remote_server and operator_client on loopback; the server renders the
# synthetic living room, fuses it into a live surfel map and streams it, foveated around a scripted
# gaze, through every profile in turn; the statistics are printed side by side.
#   scripts/demo.sh [--scene living_room|office|balloon | --map FILE] [--seconds S per profile] [--profiles "..."]
# (scripts/demo_oneshot.sh runs the offline one-shot mode with PSNRs instead.)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
SOURCE=(--scene living_room)
SECONDS_PER=4
PROFILES="F0 F1 F2 F3 FREF"
while [[ $# -gt 0 ]]; do
  case $1 in
    --map) [[ -f $2 ]] || { echo "demo: map $2 not found" >&2; exit 2; }; SOURCE=(--map "$2"); shift 2 ;;
    --scene) SOURCE=(--scene "$2"); shift 2 ;;
    --seconds) SECONDS_PER=$2; shift 2 ;;
    --profiles) PROFILES=$2; shift 2 ;;
    *) echo "demo: unknown option $1" >&2; exit 2 ;;
  esac
done
exec "$ROOT/scripts/bench_stream.sh" "${SOURCE[@]}" --profiles "$PROFILES" --operators 1 --duration "$SECONDS_PER"

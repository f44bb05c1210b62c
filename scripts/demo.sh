#!/usr/bin/env bash
# The main job: starts remote_server and operator_client on loopback, streams a real Kinect map
# with a scripted gaze through every profile in turn and prints their statistics side by side.
#   scripts/demo.sh [--map FILE] [--seconds S per profile] [--profiles "F0 F1 F2 F3 FREF"]
# (scripts/demo_oneshot.sh runs the offline one-shot mode with PSNRs instead.)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
MAP=$ROOT/../shared/data/pcl/office1.pcd
SECONDS_PER=4
PROFILES="F0 F1 F2 F3 FREF"
while [[ $# -gt 0 ]]; do
  case $1 in
    --map) MAP=$2; shift 2 ;;
    --seconds) SECONDS_PER=$2; shift 2 ;;
    --profiles) PROFILES=$2; shift 2 ;;
    *) echo "demo: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ -f $MAP ]] || { echo "demo: map $MAP not found" >&2; exit 2; }
exec "$ROOT/scripts/bench_stream.sh" --map "$MAP" --profiles "$PROFILES" --operators 1 --duration "$SECONDS_PER"

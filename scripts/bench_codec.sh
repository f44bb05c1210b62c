#!/usr/bin/env bash
# Codec benchmark on the four real Kinect clouds in ../shared/data/pcl: PCL's octree compression at
# LOW/MED/HIGH_RES_ONLINE_COMPRESSION_WITH_COLOR, Draco and `fovea` at the same geometry step and
# colour bits, `fovea` lossless-colour at 1 mm on one and on all threads, and raw. Prints the table
# and writes JSON (default results/codec_bench.json).
#   scripts/bench_codec.sh [--repeat N] [--json FILE] [--cloud NAME]... [--only SUBSTR] [--no-metrics]
# Builds first if needed (scripts/setup.sh). Times are the fastest of N runs (default 9) on a
# shared machine; the JSON also holds medians and CPU times.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${FOVEA_BUILD_DIR:-$ROOT/build}
if [[ ! -x $BUILD/bin/bench_codec ]]; then FOVEA_SKIP_INSTALL=1 "$ROOT/scripts/setup.sh"; fi
args=("$@")
[[ " ${args[*]-} " == *" --json "* ]] || { mkdir -p "$ROOT/results"; args+=(--json "$ROOT/results/codec_bench.json"); }
[[ " ${args[*]-} " == *" --repeat "* ]] || args+=(--repeat 9)
[[ -n ${FOVEA_DATA_DIR:-} ]] && args+=(--data "$FOVEA_DATA_DIR")
exec "$BUILD/bin/bench_codec" "${args[@]}"

#!/usr/bin/env bash
# Codec benchmark on the four real Kinect clouds in ../shared/data/pcl: PCL's octree compression at
# LOW/MED/HIGH_RES_ONLINE_COMPRESSION_WITH_COLOR, Draco and `fovea` at the same geometry step and
# colour bits, `fovea` lossless-colour at 1 mm on one and on all threads, and raw. Prints the table
# and writes JSON (default results/codec_bench.json), then a verdict line against docs/CODEC.md's targets.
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
json=""
for ((i = 0; i < ${#args[@]}; i++)); do [[ ${args[i]} == --json ]] && json=${args[i + 1]}; done
"$BUILD/bin/bench_codec" "${args[@]}"
# The verdict against docs/CODEC.md's targets, from the JSON: at each PCL profile's precision,
# fovea (all threads) no more bytes than PCL and no lower D1 PSNR; the speed target (10x PCL) is
# reported beside it.
python3 - "$json" <<'PY'
import json, sys
rows = json.load(open(sys.argv[1]))
rows = rows["results"] if isinstance(rows, dict) and "results" in rows else rows
pairs = met = fast = 0
for p in (r for r in rows if r["codec"] == "pcl_octree"):
    f = [r for r in rows if r["codec"] == "fovea" and r["cloud"] == p["cloud"] and r["precision"] == p["precision"]
         and "threads=1" not in r["settings"]]
    if not f:
        continue
    f = f[0]
    pairs += 1
    met += f["bytes"] <= p["bytes"] and not ((f["psnr_d1_db"] or 0) < (p["psnr_d1_db"] or 0))
    fast += p["encode_ms"] >= 10 * f["encode_ms"] and p["decode_ms"] >= 10 * f["decode_ms"]
if not pairs:
    print("bench_codec: no verdict (no fovea/PCL pair in the selection)")
else:
    print("bench_codec: %s (fovea <= PCL's bytes with >= its D1 PSNR in %d/%d cloud x precision pairs); "
          "encode and decode >= 10x faster than PCL in %d/%d" % ("PASS" if met == pairs else "FAIL", met, pairs, fast, pairs))
print("bench_codec: results in %s" % sys.argv[1])
PY

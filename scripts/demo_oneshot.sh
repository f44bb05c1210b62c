#!/usr/bin/env bash
# The main job today: foveate a real Kinect cloud for one eye/gaze with every profile (one-shot
# mode), decode each result on the operator side and print points, bytes and PSNRs side by side.
#   scripts/demo_oneshot.sh [MAP.pcd] [OUTDIR]     (OUTDIR default: a new directory under /tmp, named)
# Columns: points in/out, encoded bytes, d0 (the distance to the gaze point that sizes the cones), the
# partition and sampling times, and the PSNRs of the decoded cloud against the map (volumetric
# density vd, point-to-point D1; inf = identical).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BUILD_DIR:-$ROOT/build}/bin
MAP=${1:-$ROOT/../shared/data/pcl/office1.pcd}
OUT=${2:-$(mktemp -d "${TMPDIR:-/tmp}/fovea-oneshot.XXXXXX")}
EYE=${FOVEA_EYE:-0,0,0}
GAZE=${FOVEA_GAZE:-0.1,0.05,1}
[[ -x $BIN/remote_server ]] || "$ROOT/scripts/setup.sh"
[[ -f $MAP ]] || { echo "demo: map $MAP not found" >&2; exit 2; }
mkdir -p "$OUT"
echo "demo_oneshot: writing to $OUT"
printf '%-5s %9s %9s %10s %8s %9s %9s %10s %10s\n' profile points_in points_out bytes d0_m part_ms samp_ms psnr_vd_db psnr_d1_db
for p in F0 F1 F2 F3 FREF; do
  "$BIN/remote_server" --once --log-level warn --map "$MAP" --profile "$ROOT/config/profiles/$p.yaml" \
    --eye "$EYE" --gaze "$GAZE" --dump "$OUT/$p" --dump-pcd
  "$BIN/operator_client" --log-level warn --decode "$OUT/$p" --reference "$MAP" --metrics-out "$OUT/$p/metrics.json"
  python3 - "$OUT/$p" <<'PY'
import json, sys
d = sys.argv[1]
s = json.load(open(d + "/stats.json")); m = json.load(open(d + "/metrics.json"))
f = lambda v: "inf" if v is None else "%.2f" % v
t = s["timings_ms"]
print("%-5s %9d %9d %10d %8.3f %9.2f %9.2f %10s %10s" % (s["profile"], s["points_in"], s["points_out"], s["bytes"],
      s["d0_m"], t["partition"], t["sampling"], f(m["psnr_vd_db"]), f(m["psnr_d1_db"])))
PY
done
echo "demo: regions, stats.json, metrics.json and decoded PCDs (all.pcd) under $OUT/<profile>/"

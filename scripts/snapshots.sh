#!/usr/bin/env bash
# README pictures from the real system: a remote_server streaming a map on loopback and one
# operator_client per profile and colouring, each writing the offscreen snapshot of its last frame
# (--snapshot, EGL on Mesa's software rasterizer: no display needed). The gaze is the viewer's
# camera ray through viewer.gaze_point, so every picture has the same camera and gaze. Writes
# DIR/<PROFILE>.png, DIR/<PROFILE>_regions.png and the side-by-side strips
# DIR/profiles.png (natural colours) and DIR/profiles_regions.png (regions coloured).
# With --viewer (needs Xvfb and ImageMagick) also the desktop viewer's window, grabbed under Xvfb by
# the viewer test: DIR/viewer_regions.png (regions coloured) and DIR/viewer_points.png (every point
# one pixel: the density falls off from the pointer). Every picture in docs/images comes from here
# except evaluation_summary.png (scripts/evaluate.py).
#   scripts/snapshots.sh [--map FILE] [--profiles "F0 F2 FREF"] [--out DIR] [--port P] [--viewer]
#                        [--duration S] [--set key=value ...]   (--set goes to every operator_client,
#                        e.g. --set viewer.target_m=[0,0,-1] --set viewer.up=[0,1,0] for a y-up map)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BUILD_DIR:-$ROOT/build}/bin
MAP=$ROOT/../shared/data/pcl/office1.pcd
PROFILES="F0 F2 FREF"
OUT=$ROOT/docs/images
PORT=49300
DURATION=2.5
EXTRA=()
VIEWER=0
# The pictures' camera: 4:3 like the Kinect that took office1, the gaze on the cluttered desk.
# A later --set of the same key wins.
VIEW=(--set viewer.width_px=960 --set viewer.height_px=720 --set viewer.fov_y_deg=50 --set "viewer.gaze_point=[0.2,0.65]")
while [[ $# -gt 0 ]]; do
  case $1 in
    --map) MAP=$2; shift 2 ;;
    --profiles) PROFILES=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --port) PORT=$2; shift 2 ;;
    --duration) DURATION=$2; shift 2 ;;
    --viewer) VIEWER=1; shift ;;
    --set) EXTRA+=(--set "$2"); shift 2 ;;
    *) echo "snapshots: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ -f $MAP ]] || { echo "snapshots: map $MAP not found" >&2; exit 2; }
[[ -x $BIN/operator_client ]] || { echo "snapshots: build first ($BIN/operator_client missing)" >&2; exit 2; }
command -v convert >/dev/null || { echo "snapshots: ImageMagick's convert is needed for the strips" >&2; exit 2; }
mkdir -p "$OUT"

"$BIN/remote_server" --config "$ROOT/config/server.yaml" --map "$MAP" --port "$PORT" --log-level warn \
  --set server.listen_address=127.0.0.1 &
SRV=$!
trap 'kill $SRV 2>/dev/null; wait $SRV 2>/dev/null || true' EXIT
for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/"$PORT") 2>/dev/null && break; sleep 0.1; done

plain=() coloured=()
for p in $PROFILES; do
  for mode in plain regions; do
    file=$OUT/$p.png
    flags=()
    if [[ $mode == regions ]]; then file=$OUT/${p}_regions.png; flags=(--snapshot-regions); fi
    "$BIN/operator_client" --config "$ROOT/config/client.yaml" --server "127.0.0.1:$PORT" --profile "$p" \
      --gaze viewer --duration "$DURATION" --snapshot "$file" "${flags[@]}" --log-level warn "${VIEW[@]}" "${EXTRA[@]}"
    echo "snapshots: $file"
  done
  plain+=("$OUT/$p.png")
  coloured+=("$OUT/${p}_regions.png")
done
# Side by side, half size (the full-size pictures stay next to them).
convert "${plain[@]}" -resize 50% +append "$OUT/profiles.png"
convert "${coloured[@]}" -resize 50% +append "$OUT/profiles_regions.png"
echo "snapshots: $OUT/profiles.png $OUT/profiles_regions.png"
if [[ $VIEWER == 1 ]]; then
  shots=$(mktemp -d)
  # The viewer test streams office1.pcd to `operator_client --viewer` under Xvfb and keeps its screenshots.
  # Its checks (gaze under the pointer, density, key 4) must pass for the pictures to count; a busy
  # machine can miss the key press, so a second try.
  viewer_run() {
    KEEP_SHOTS=$shots bash "$ROOT/tests/operator_client/viewer/viewer_xvfb_test.sh" "$BIN" "$ROOT" "$(dirname "$(dirname "$MAP")")" \
      >"$shots/log" 2>&1
  }
  viewer_run || viewer_run || { echo "snapshots: the viewer run failed: $(tail -3 "$shots/log")" >&2; rm -rf "$shots"; exit 1; }
  cp "$shots/regions.png" "$OUT/viewer_regions.png"
  cp "$shots/dots.png" "$OUT/viewer_points.png"
  rm -rf "$shots"
  echo "snapshots: $OUT/viewer_regions.png $OUT/viewer_points.png"
fi

#!/usr/bin/env bash
# PNG render of a fused surfel map: fuses a capture source once with remote_server --export-map
# (and --export-trajectory), then splats the stable surfels with a z-buffer from a viewpoint behind
# the camera path (1 m back along the mean viewing direction), with Debian's python3-numpy + PIL.
#   scripts/render_map.sh [OUT.png] [DATASET_DIR] [gt|icp]
# Default: results/redkitchen_map.png, the redkitchen frames of the data directory, icp tracking.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BIN_DIR:-$ROOT/build/bin}
DATA=${FOVEA_DATA_DIR:-$ROOT/../shared/data}
OUT=${1:-$ROOT/results/redkitchen_map.png}
DIR=${2:-$DATA/redkitchen}
TRACK=${3:-icp}
PY=/usr/bin/python3
[[ -x $BIN/remote_server ]] || { echo "render_map: $BIN/remote_server missing (build first)" >&2; exit 2; }
[[ -d $DIR ]] || { echo "render_map: $DIR: no such dataset directory" >&2; exit 2; }
$PY -c 'import numpy, PIL' 2>/dev/null || { echo "render_map: needs python3-numpy and python3-pil" >&2; exit 2; }
T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
"$BIN/remote_server" --config "$ROOT/config/server.yaml" --source frames --path "$DIR" --track "$TRACK" \
  --export-map "$T/map.ply" --export-trajectory "$T/traj.txt" --log-level warn
mkdir -p "$(dirname "$OUT")"
$PY - "$T/map.ply" "$T/traj.txt" "$OUT" <<'PYEOF'
import sys
import numpy as np
from PIL import Image

ply, traj, out = sys.argv[1:4]
data = open(ply, "rb").read()
end = data.index(b"end_header\n") + len(b"end_header\n")
header = data[:end].decode("ascii").splitlines()
n = next(int(l.split()[2]) for l in header if l.startswith("element vertex"))
props = [l.split()[2] for l in header[header.index(next(l for l in header if l.startswith("element vertex"))) + 1:]
         if l.startswith("property")][:6]
assert props == ["x", "y", "z", "red", "green", "blue"], props
v = np.frombuffer(data, dtype=np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")]),
                  count=n, offset=end)
P = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)
C = np.stack([v["r"], v["g"], v["b"]], 1)

def quat_to_R(x, y, z, w):
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
poses = [list(map(float, l.split())) for l in open(traj) if l.strip() and not l.startswith("#")]
mid = poses[len(poses) // 2]
R = quat_to_R(*mid[4:8])
eye = np.array(mid[1:4]) - 1.0 * R[:, 2]  # 1 m behind the middle camera, same orientation
W, H, f = 1280, 960, 1050.0
Pc = (P - eye) @ R  # world -> camera (R is camera-to-world)
ok = Pc[:, 2] > 0.1
Pc, Cc = Pc[ok], C[ok]
u = np.round(f * Pc[:, 0] / Pc[:, 2] + W / 2).astype(int)
w = np.round(f * Pc[:, 1] / Pc[:, 2] + H / 2).astype(int)
order = np.argsort(-Pc[:, 2])  # far first, near last (near wins)
img = np.full((H, W, 3), 255, np.uint8)
for du in (0, 1):
    for dv in (0, 1):
        uu, vv = u[order] + du, w[order] + dv
        m = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
        img[vv[m], uu[m]] = Cc[order][m]
Image.fromarray(img).save(out)
print(f"render_map: {n} surfels, {int(ok.sum())} in view -> {out}")
PYEOF

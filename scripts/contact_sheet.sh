#!/usr/bin/env bash
# Contact sheet of the synthetic scenes: for each scene (living_room, office, balloon) a few frames
# spread over the camera path, as colour | depth | normals (normals from the depth image, so the
# noise model shows). Renders with build/bin/remote_server --export-dataset, composes with Debian's
# python3-numpy and python3-matplotlib.
#   scripts/contact_sheet.sh [OUT.png] [FRAMES_PER_SCENE] [noise: on|off]
# Default: results/contact_sheet.png, 3 frames per scene, noise on.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${FOVEA_BIN_DIR:-$ROOT/build/bin}
OUT=${1:-$ROOT/results/contact_sheet.png}
N=${2:-3}
NOISE=${3:-on}
PY=/usr/bin/python3  # Debian's, where python3-numpy and python3-matplotlib live
[[ -x $BIN/remote_server ]] || { echo "contact_sheet: $BIN/remote_server missing (run scripts/setup.sh)" >&2; exit 2; }
$PY -c 'import numpy, matplotlib' 2>/dev/null || { echo "contact_sheet: needs python3-numpy and python3-matplotlib (scripts/setup.sh installs them)" >&2; exit 2; }
[[ $NOISE == on || $NOISE == off ]] || { echo "contact_sheet: noise must be on or off" >&2; exit 2; }
T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
PERIOD=30
for scene in living_room office balloon; do
  # One frame every PERIOD/N seconds: N frames spread over the whole closed path.
  rate=$(awk -v n="$N" -v p="$PERIOD" 'BEGIN { printf "%.9f", n / p }')
  noise=$([[ $NOISE == on ]] && echo true || echo false)
  printf 'source:\n  type: synthetic\n  rate_hz: %s\n  synthetic: {scene: %s, noise: %s, trajectory_period_s: %s}\n' \
    "$rate" "$scene" "$noise" "$PERIOD" >"$T/$scene.yaml"
  "$BIN/remote_server" --config "$T/$scene.yaml" --export-dataset "$T/$scene" --frames "$N" --log-level warn
done
mkdir -p "$(dirname "$OUT")"
$PY - "$T" "$OUT" "$N" <<'PYEOF'
import sys, os
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from PIL import Image

root, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
scenes = ["living_room", "office", "balloon"]

def read_list(path):
    rows = []
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        t, f = line.split()[:2]
        rows.append((float(t), f))
    return rows

def normals(z, fx, fy, cx, cy):
    h, w = z.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    P = np.dstack(((u - cx) / fx * z, (v - cy) / fy * z, z))
    du = np.zeros_like(P); dv = np.zeros_like(P)
    du[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dv[1:-1, :] = P[2:, :] - P[:-2, :]
    nrm = np.cross(dv, du)
    length = np.linalg.norm(nrm, axis=2, keepdims=True)
    nrm = np.where(length > 0, nrm / np.maximum(length, 1e-12), 0)
    flip = np.sum(nrm * P, axis=2) > 0
    nrm[flip] *= -1
    valid = (z > 0)
    valid[:, 1:-1] &= (z[:, 2:] > 0) & (z[:, :-2] > 0)
    valid[1:-1, :] &= (z[2:, :] > 0) & (z[:-2, :] > 0)
    img = (nrm * [1, -1, -1] * 0.5 + 0.5)  # camera frame → x right, y up, z towards the viewer
    img[~valid] = 0
    return np.clip(img, 0, 1)

fig, axes = plt.subplots(len(scenes) * n, 3, figsize=(3 * 3.2, len(scenes) * n * 2.55), dpi=100)
for si, scene in enumerate(scenes):
    d = os.path.join(root, scene)
    k = [float(x) for x in open(os.path.join(d, "intrinsics.txt")).read().split("\n")[1].split()]
    fx, fy, cx, cy = k[2:6]
    rgb = read_list(os.path.join(d, "rgb.txt"))
    dep = read_list(os.path.join(d, "depth.txt"))
    for fi in range(n):
        r = si * n + fi
        colour = np.asarray(Image.open(os.path.join(d, rgb[fi][1])))
        z = np.asarray(Image.open(os.path.join(d, dep[fi][1]))).astype(np.float64) / 5000.0
        axes[r, 0].imshow(colour)
        zm = np.ma.masked_where(z <= 0, z)
        cmap = matplotlib.colormaps["turbo"].copy(); cmap.set_bad("black")
        axes[r, 1].imshow(zm, cmap=cmap, vmin=0.4, vmax=6.0)
        axes[r, 2].imshow(normals(z, fx, fy, cx, cy))
        valid = 100.0 * np.count_nonzero(z > 0) / z.size
        axes[r, 0].set_ylabel(f"{scene}\nt = {rgb[fi][0]:.1f} s", fontsize=8)
        axes[r, 1].set_title(f"depth 0.4–6 m, {valid:.0f}% valid", fontsize=7)
        for c in range(3):
            axes[r, c].set_xticks([]); axes[r, c].set_yticks([])
axes[0, 0].set_title("colour", fontsize=9)
axes[0, 2].set_title("normals (from depth)", fontsize=9)
fig.tight_layout()
fig.savefig(out)
print(out)
PYEOF
[[ -s $OUT ]] || { echo "contact_sheet: $OUT was not written" >&2; exit 1; }

#!/usr/bin/env bash
# The desktop viewer under Xvfb with Mesa: a real remote_server streams office1.pcd on loopback, the
# mouse pointer is put somewhere off-centre, `operator_client --viewer` runs for a few seconds and a
# screenshot of the X screen is taken (ImageMagick's import, i.e. what the window really shows).
#   run A: regions coloured — the fovea colour must sit around the pointer (mouse as gaze) and the
#          near-peripheral colour 18–30° away; the statistics line must be drawn;
#   run B: every point one pixel — lit pixels per area (point density on screen) must be far higher
#          in the fovea than in the near periphery; then key 4 must switch the stream to FREF.
#   viewer_xvfb_test.sh BIN_DIR SOURCE_DIR DATA_DIR      (exit 77 = skipped; KEEP_SHOTS=DIR keeps them)
set -uo pipefail
BIN=$1 SRC=$2 DATA=$3
MAP=$DATA/pcl/office1.pcd
skip() { echo "SKIP: $*"; exit 77; }
fail() { echo "FAIL: $*"; exit 1; }
if [[ ! -f $MAP ]]; then
  [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]] && fail "required test data missing: $MAP"
  skip "test data missing: $MAP"
fi
command -v Xvfb > /dev/null || skip "Xvfb is not installed (Debian: xvfb)"
command -v import > /dev/null || skip "ImageMagick's import is not installed (Debian: imagemagick)"
PY=""
for p in python3 /usr/bin/python3; do "$p" -c "import numpy" 2>/dev/null && { PY=$p; break; }; done
[[ -n $PY ]] || skip "python3 with numpy is needed (python3-numpy)"

PORT=29140
W=1280 H=720
WORK=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; wait 2>/dev/null; rm -rf "$WORK"; }
trap cleanup EXIT

Xvfb -displayfd 3 -screen 0 ${W}x${H}x24 -nolisten tcp -noreset 3> "$WORK/display" 2> "$WORK/xvfb.log" &
pids+=($!)
for _ in $(seq 100); do [[ -s $WORK/display ]] && break; sleep 0.05; done
[[ -s $WORK/display ]] || { cat "$WORK/xvfb.log"; fail "Xvfb did not start"; }
export DISPLAY=:$(head -1 "$WORK/display")
# The pointer, off-centre, where the gaze must follow it (Xvfb starts it at the centre). Moved with
# libX11's XWarpPointer through ctypes (no extra tool needed).
PX=540 PYX=330
"$PY" - $PX $PYX <<'PY' || fail "cannot move the X pointer"
import ctypes, sys
x = ctypes.CDLL("libX11.so.6")
x.XOpenDisplay.restype = ctypes.c_void_p
x.XOpenDisplay.argtypes = [ctypes.c_char_p]
x.XDefaultRootWindow.restype = ctypes.c_ulong
x.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
x.XWarpPointer.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_ulong] + [ctypes.c_int] * 2 + [ctypes.c_uint] * 2 + [ctypes.c_int] * 2
x.XSync.argtypes = [ctypes.c_void_p, ctypes.c_int]
x.XCloseDisplay.argtypes = [ctypes.c_void_p]
d = x.XOpenDisplay(None)
assert d, "no display"
x.XWarpPointer(d, 0, x.XDefaultRootWindow(d), 0, 0, 0, 0, int(sys.argv[1]), int(sys.argv[2]))
x.XSync(d, 0)
x.XCloseDisplay(d)
PY

"$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$MAP" --port $PORT --log-level warn \
  --set server.listen_address=127.0.0.1 &
pids+=($!)
for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/$PORT) 2>/dev/null && break; sleep 0.1; done

press_key() {  # KEYSYM: a key press and release through XTEST (to the window under the pointer)
  "$PY" - "$1" <<'PY'
import ctypes, sys
x, t = ctypes.CDLL("libX11.so.6"), ctypes.CDLL("libXtst.so.6")
x.XOpenDisplay.restype = ctypes.c_void_p
x.XOpenDisplay.argtypes = [ctypes.c_char_p]
x.XStringToKeysym.restype = ctypes.c_ulong
x.XStringToKeysym.argtypes = [ctypes.c_char_p]
x.XKeysymToKeycode.restype = ctypes.c_ubyte
x.XKeysymToKeycode.argtypes = [ctypes.c_void_p, ctypes.c_ulong]
t.XTestFakeKeyEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_ulong]
x.XFlush.argtypes = x.XCloseDisplay.argtypes = [ctypes.c_void_p]
d = x.XOpenDisplay(None)
code = x.XKeysymToKeycode(d, x.XStringToKeysym(sys.argv[1].encode()))
assert code, "no keycode"
t.XTestFakeKeyEvent(d, code, 1, 0)
t.XTestFakeKeyEvent(d, code, 0, 0)
x.XFlush(d)
x.XCloseDisplay(d)
PY
}

run_viewer() {  # NAME, KEY to press after the screenshot (or -), extra client flags...
  local name=$1 key=$2; shift 2
  "$BIN/operator_client" --config "$SRC/config/client.yaml" --server 127.0.0.1:$PORT --profile F2 --viewer \
    --duration 7 --set viewer.width_px=$W --set viewer.height_px=$H --stats-out "$WORK/$name.jsonl" "$@" \
    > "$WORK/$name.log" 2>&1 &
  local c=$!
  sleep 5
  import -window root "$WORK/$name.png" || fail "screenshot $name"
  [[ $key == - ]] || press_key "$key" || fail "cannot send key $key"
  wait $c || { cat "$WORK/$name.log"; fail "viewer run $name exited with $?"; }
  grep -q "viewer: llvmpipe\|viewer: .*Mesa\|viewer: " "$WORK/$name.log" || { cat "$WORK/$name.log"; fail "no GL context line"; }
  convert "$WORK/$name.png" -depth 8 "rgb:$WORK/$name.rgb" || fail "convert $name"
}
run_viewer regions - --set viewer.color_regions=true
# Key 4 after the screenshot: the profile switches to FREF at run time.
run_viewer dots 4 --set viewer.splat_scale=0.001 --set viewer.min_splat_px=1 --set viewer.max_splat_px=1 \
  --set viewer.show_gaze=false
grep -q "profile FREF requested" "$WORK/dots.log" || { cat "$WORK/dots.log"; fail "key 4 did not request FREF"; }
tail -1 "$WORK/dots.jsonl" | grep -q '"profile":"FREF"' || fail "the run did not end on FREF: $(tail -1 "$WORK/dots.jsonl")"
echo "key 4: profile switched to FREF"
grep -h "viewer: " "$WORK"/regions.log | head -2
if [[ -n ${KEEP_SHOTS:-} ]]; then mkdir -p "$KEEP_SHOTS" && cp "$WORK"/*.png "$KEEP_SHOTS"/; fi

"$PY" - "$WORK" $W $H $PX $PYX <<'PY' || fail "screenshot statistics"
import math, sys
import numpy as np
work, W, H, px, py = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
A = np.fromfile(work + "/regions.rgb", dtype=np.uint8).reshape(H, W, 3).astype(int)
D = np.fromfile(work + "/dots.rgb", dtype=np.uint8).reshape(H, W, 3).astype(int)
def near(img, rgb, tol=3):
    c = np.round(np.array(rgb) * 255)
    return np.all(np.abs(img - c) < tol, axis=2)
fovea_c, near_c = (1.0, 0.25, 0.20), (0.30, 0.90, 0.35)   # region_color(0), region_color(3)
bg = np.all(A < [30, 30, 35], axis=2)
body = np.zeros((H, W), bool); body[24:H - 24] = True     # without the text bands
# Mouse as gaze: the fovea-coloured pixels are centred on the pointer.
fy, fx = np.nonzero(near(A, fovea_c) & body)
assert len(fx) > 500, "only %d fovea pixels" % len(fx)
cx, cy = fx.mean(), fy.mean()
print("fovea colour: %d pixels centred at (%.1f, %.1f); pointer at (%.0f, %.0f)" % (len(fx), cx, cy, px, py))
assert math.hypot(cx - px, cy - py) < 12, "the fovea is not where the pointer is"
f = (H / 2) / math.tan(math.radians(30))                   # focal length of the 60° camera, px
yy, xx = np.mgrid[0:H, 0:W]
ecc = np.degrees(np.arctan(np.hypot(xx + 0.5 - px, yy + 0.5 - py) / f))
ring = (ecc >= 21) & (ecc < 27) & body & ~bg
share = near(A, near_c)[ring].mean()
print("near-peripheral colour 21-27 deg from the gaze: %.2f of the scene pixels there" % share)
assert ring.sum() > 1000 and share > 0.6, "regions are not where the partition puts them"
ink = near(A[:20], (0.95, 0.95, 0.90), tol=4).sum()
print("statistics line: %d ink pixels" % ink)
assert ink > 200, "no statistics line"
# Density: with 1-pixel points the share of lit pixels is the point density on screen.
lit = ~np.all(D < [30, 30, 35], axis=2)
scene = body & ~bg
fov, per = lit[(ecc < 4.5) & scene].mean(), lit[(ecc >= 18) & (ecc < 30) & scene].mean()
print("lit share with 1-px points: fovea %.3f, near periphery (18-30 deg) %.3f, ratio %.1f" % (fov, per, fov / max(per, 1e-9)))
assert fov > 0.3 and fov > 5 * per, "the fovea is not denser than the periphery"
PY
echo PASS

#!/usr/bin/env bash
# The rendering handoff end to end: a real remote_server streams office1.pcd on loopback, a real
# operator_client writes every frame into shared memory (--handoff shm:NAME) and dumps the same
# frames as PLY; the example reader (fast, and deliberately slower than the frame rate) and a
# Python reader read the segment meanwhile; the Python side then checks the textures against the
# dumps (Eq. 3 positions in Unreal centimetres, colours, regions, counts). Also checks the exit
# snapshot (--snapshot, offscreen) and that a bad handoff target exits 2 with one clear line.
#   handoff_e2e_test.sh BIN_DIR SOURCE_DIR DATA_DIR      (exit 77 = skipped)
set -uo pipefail
BIN=$1 SRC=$2 DATA=$3
MAP=$DATA/pcl/office1.pcd
if [[ ! -f $MAP ]]; then
  [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]] && { echo "FAIL: required test data missing: $MAP"; exit 1; }
  echo "SKIP: test data missing: $MAP"; exit 77
fi
# A Python with numpy (Debian's python3-numpy lives in /usr/bin/python3, which a pyenv may shadow).
PY=""
for p in python3 /usr/bin/python3; do "$p" -c "import numpy" 2>/dev/null && { PY=$p; break; }; done
[[ -n $PY ]] || { echo "SKIP: python3 with numpy is needed (python3-numpy)"; exit 77; }
PORT=29120
NAME=fovea_e2e_$$
WORK=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; wait 2>/dev/null; rm -rf "$WORK"; }
trap cleanup EXIT
fail() { echo "FAIL: $*"; exit 1; }

# Bad input: one error line, exit status 2.
out=$("$BIN/operator_client" --server 127.0.0.1:1 --handoff tcp:nope --duration 1 2>&1); rc=$?
[[ $rc == 2 && $out == *"handoff.target"* ]] || fail "bad --handoff: rc $rc, output: $out"

"$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$MAP" --port $PORT --log-level warn \
  --set server.listen_address=127.0.0.1 &
pids+=($!)
for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/$PORT) 2>/dev/null && break; sleep 0.1; done

# Readers first: they wait for the segment to appear.
"$BIN/fovea_handoff_reader" "$NAME" --frames 40 --timeout-s 20 > "$WORK/reader_fast.jsonl" 2> "$WORK/reader_fast.err" &
r1=$!
"$BIN/fovea_handoff_reader" "$NAME" --frames 8 --slow-ms 60 --timeout-s 20 > "$WORK/reader_slow.jsonl" 2> "$WORK/reader_slow.err" &
r2=$!
"$PY" "$SRC/tests/operator_client/handoff/handoff_check.py" read "$NAME" "$WORK" --frames 15 --timeout-s 20 > "$WORK/py.log" 2>&1 &
r3=$!
mkdir -p "$WORK/dump"
"$BIN/operator_client" --config "$SRC/config/client.yaml" --server 127.0.0.1:$PORT --profile F2 --gaze viewer \
  --duration 5 --handoff "shm:$NAME" --dump-pcd "$WORK/dump" --dump-format ply --set output.dump_every=1 \
  --stats-out "$WORK/stats.jsonl" --snapshot "$WORK/last.png" --log-level warn > "$WORK/client.log" 2>&1
rc=$?
[[ $rc == 0 ]] || { cat "$WORK/client.log"; fail "operator_client exited with $rc"; }
wait $r1 || { cat "$WORK/reader_fast.err"; fail "fast reader failed"; }
wait $r2 || { cat "$WORK/reader_slow.err"; fail "slow reader failed"; }
wait $r3 || { cat "$WORK/py.log"; fail "python reader failed"; }
cat "$WORK/reader_fast.err" "$WORK/reader_slow.err" "$WORK/py.log"
[[ ! -e /dev/shm/$NAME ]] || fail "the segment outlived the client"
[[ $(wc -l < "$WORK/reader_fast.jsonl") -eq 40 ]] || fail "fast reader: $(wc -l < "$WORK/reader_fast.jsonl") frames"
[[ $(wc -l < "$WORK/reader_slow.jsonl") -eq 8 ]] || fail "slow reader: $(wc -l < "$WORK/reader_slow.jsonl") frames"
ls "$WORK"/dump/*.ply > /dev/null 2>&1 || fail "no PLY dumps"
# The exit snapshot (offscreen, no display): a 1280x720 PNG.
"$PY" - "$WORK/last.png" <<'PY' || fail "exit snapshot"
import struct, sys
d = open(sys.argv[1], "rb").read()
assert d[:8] == b"\x89PNG\r\n\x1a\n" and d[12:16] == b"IHDR", "not a PNG"
w, h = struct.unpack(">II", d[16:24])
assert (w, h) == (1280, 720) and len(d) > 20000, (w, h, len(d))
print("exit snapshot: %dx%d, %d bytes" % (w, h, len(d)))
PY
"$PY" "$SRC/tests/operator_client/handoff/handoff_check.py" verify "$WORK" || fail "verification"
# The slow reader skips frames (it needs two frame periods per copy) but never shows a torn one.
"$PY" - "$WORK/reader_slow.jsonl" <<'PY' || fail "slow reader frames"
import json, sys
lines = [json.loads(l) for l in open(sys.argv[1])]
ids = [j["frame_id"] for j in lines]
assert all(j["consistent"] for j in lines)
assert max(b - a for a, b in zip(ids, ids[1:])) >= 2, "a 60 ms reader should skip frames at 30 frames/s: %s" % ids
print("slow reader: frames", ids)
PY
echo "PASS"

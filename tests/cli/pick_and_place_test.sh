#!/usr/bin/env bash
# scripts/pick_and_place.sh end to end: every target reached within 5 mm over real sockets, progress
# lines while it runs and a PASS/FAIL verdict at the end.
set -u
SRC=$1 DATA=$2
if [[ ! -f $DATA/pcl/office1.pcd ]]; then
  [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]] && { echo "FAIL: required test data missing"; exit 1; }
  echo "SKIP: test data missing"; exit 0
fi
ERR=$(mktemp); trap 'rm -f "$ERR"' EXIT
out=$("$SRC/scripts/pick_and_place.sh" --port 27960 2>"$ERR" | tail -n 1)
echo "$out"
cat "$ERR"
grep -Eq "^pick_and_place: +[0-9]+ / [0-9.]+ s, [0-9.]+ fps, robot: (control held by this operator|control not held|no robot state)" "$ERR" || { echo "FAIL: no progress line"; exit 1; }
grep -Eq "^pick_and_place: (PASS|FAIL) \([0-9]/7 targets within 5 mm" "$ERR" || { echo "FAIL: no verdict line"; exit 1; }
python3 - "$out" <<'PY'
import json, sys
r = json.loads(sys.argv[1])
bad = [t for t in r["targets"] if not t["error_mm"] <= 5.0]
n = len(r["targets"])
print("%d passed, %d failed" % (n - len(bad), len(bad) + (n < 7)))
for t in bad: print("FAIL: %s missed by %.2f mm" % (t["name"], t["error_mm"]))
sys.exit(1 if bad or n < 7 or r["cmd_to_state_p99_ms"] is None else 0)
PY

#!/usr/bin/env bash
# scripts/demo.sh and scripts/demo_oneshot.sh as a new user runs them: demo.sh on its own port and
# out directory, the live map fused to completion before the profiles are compared (the server's
# progress shown), the columns explained, a verdict, what to run next, and nothing written into the
# source tree; demo_oneshot.sh without arguments writes to a directory it names, not the source tree.
#   demo_test.sh SOURCE_DIR DATA_DIR     (FOVEA_BUILD_DIR: the build to use)
set -u
SRC=$1 DATA=$2
source "$(dirname "$0")/lib.sh"
has() { grep -qE -- "$2" "$1" && ok "$3" || bad "$3: no '$2' in $(basename "$1"): $(tail -4 "$1")"; }
tree_state() { git -C "$SRC" status --porcelain --untracked-files=all --ignored 2>/dev/null | grep -v "^!! build" | sort; }
before=$(tree_state)

"$SRC/scripts/demo.sh" --fuse-frames 15 --seconds 1.5 --profiles "F0 F2" --port 25600 --out "$T/demo" >"$T/out" 2>"$T/err"
rc=$?
[[ $rc -eq 0 ]] && ok "demo.sh exit 0" || bad "demo.sh exit $rc: $(tail -5 "$T/err")"
cat "$T/out" "$T/err" >"$T/all"
has "$T/all" "^demo: writing to $T/demo; control port 25600" "demo.sh names its out directory and port"
has "$T/all" "map: live, [0-9]+ stable surfels, 1[0-5] frames fused \(source ended[^)]*\); [0-9]+ surfels \([0-9]+ % stable\), [0-9]+ frames skipped, tracking " "demo.sh waits for the complete map"
has "$T/all" "^F0 +1 +1 +[0-9.]+ " "demo.sh: F0 row"
has "$T/all" "^F2 +1 +1 +[0-9.]+ " "demo.sh: F2 row"
has "$T/all" "m2p = motion-to-photon" "demo.sh explains m2p"
has "$T/all" "c2r = capture-to-ready" "demo.sh explains c2r"
has "$T/all" "^bench_stream: (PASS|FAIL)" "demo.sh verdict"
has "$T/all" "^demo: next" "demo.sh points at what to run next"
[[ -s $T/demo/stream_bench.json ]] && ok "demo.sh results in --out" || bad "demo.sh: no $T/demo/stream_bench.json"
"$SRC/scripts/demo.sh" --port 1x >/dev/null 2>"$T/err2"; rc=$?
[[ $rc -eq 2 ]] && grep -q -- "--port" "$T/err2" && ok "demo.sh --port 1x: exit 2" || bad "demo.sh --port 1x: exit $rc"

if [[ -f $DATA/pcl/office1.pcd ]]; then
  TMPDIR=$T "$SRC/scripts/demo_oneshot.sh" "$DATA/pcl/office1.pcd" >"$T/one" 2>&1; rc=$?
  [[ $rc -eq 0 ]] && ok "demo_oneshot.sh exit 0" || bad "demo_oneshot.sh exit $rc: $(tail -3 "$T/one")"
  dir=$(sed -n 's/^demo_oneshot: writing to //p' "$T/one")
  [[ $dir == "$T"/fovea-oneshot.* && -s $dir/F2/stats.json ]] && ok "demo_oneshot.sh writes to a temp directory it names" \
    || bad "demo_oneshot.sh out directory '$dir'"
  has "$T/one" "^FREF " "demo_oneshot.sh: FREF row"
else
  [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]] && bad "required test data missing: $DATA/pcl/office1.pcd"
  echo "SKIP demo_oneshot.sh: test data missing"
fi
after=$(tree_state)
[[ $before == "$after" ]] && ok "nothing written into the source tree" || bad "the source tree changed: $(diff <(echo "$before") <(echo "$after"))"
summary

#!/usr/bin/env bash
# Every picture in docs/images is made by a script, so that it can be brought up to date: the
# profile snapshots by scripts/snapshots.sh (run here into a temporary directory with one profile
# and checked to produce them), the viewer window by snapshots.sh --viewer (which runs the viewer
# test, itself the viewer_xvfb test: not run twice here), the evaluation plot by scripts/evaluate.py.
# And every picture the docs show exists.
#   docs_images_test.sh SOURCE_DIR DATA_DIR      (FOVEA_BUILD_DIR: the build to use; exit 77 = skipped)
set -u
SRC=$1 DATA=$2
source "$(dirname "$0")/lib.sh"
if [[ ! -f $DATA/pcl/office1.pcd ]]; then
  [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]] && { echo "FAIL: required test data missing"; exit 1; }
  echo "SKIP: test data missing"; exit 77
fi
for tool in Xvfb import convert; do command -v $tool >/dev/null || { echo "SKIP: $tool not installed"; exit 77; }; done

# Which script makes what: snapshots.sh <PROFILE>.png, <PROFILE>_regions.png, the two strips, the
# viewer pictures; evaluate.py evaluation_summary.png.
PROFILES=$(sed -n 's/^PROFILES="\(.*\)"$/\1/p' "$SRC/scripts/snapshots.sh")
made=(profiles.png profiles_regions.png viewer_points.png viewer_regions.png evaluation_summary.png)
for p in $PROFILES; do made+=("$p.png" "${p}_regions.png"); done
grep -q "evaluation_summary.png" "$SRC/scripts/evaluate.py" || bad "evaluate.py does not write evaluation_summary.png"
# The web view's screenshots come from its browser tests (tests/web/*_test.mjs, run by ctest).
for c in "web_view.png browser_test.mjs" "web_view_regions.png browser_test.mjs" "web_view_live_room.png live_room_test.mjs"; do
  read -r n script <<<"$c"
  grep -q "\"$n\"" "$SRC/tests/web/$script" && made+=("$n") || bad "tests/web/$script does not write $n"
done
for n in viewer_points.png viewer_regions.png; do
  grep -q "cp .*\$OUT/$n\"" "$SRC/scripts/snapshots.sh" || bad "snapshots.sh --viewer does not write $n"
done
for f in "$SRC"/docs/images/*.png; do
  n=$(basename "$f")
  [[ " ${made[*]} " == *" $n "* ]] && ok "docs/images/$n is made by a script" || bad "docs/images/$n: no script makes it"
done
for n in $(grep -ho "images/[A-Za-z0-9_]*\.png" "$SRC"/README.md "$SRC"/docs/*.md | sort -u); do
  [[ -f $SRC/docs/$n ]] && ok "docs/$n shown and present" || bad "docs/$n shown but missing"
done

"$SRC/scripts/snapshots.sh" --profiles F2 --out "$T/img" --port 25700 >"$T/log" 2>&1
rc=$?
[[ $rc -eq 0 ]] && ok "snapshots.sh exit 0" || bad "snapshots.sh exit $rc: $(tail -4 "$T/log")"
for n in F2.png F2_regions.png profiles.png profiles_regions.png; do
  [[ -s $T/img/$n ]] && [[ $(identify -format %w "$T/img/$n" 2>/dev/null) -gt 100 ]] && ok "snapshots.sh made $n" || bad "snapshots.sh did not make $n"
done
summary

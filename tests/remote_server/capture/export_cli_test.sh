#!/usr/bin/env bash
# remote_server --export-dataset on the real binary: a TUM dataset with ground truth for good input;
# exit 2 and one error line naming the option, file or key for bad input.
set -u
BIN=$1 SRC=$2 DATA=$3
source "$(dirname "$0")/../../cli/lib.sh"
rs() { "$BIN/remote_server" --log-level warn "$@"; }

printf 'source:\n  width: 160\n  height: 120\n  synthetic: {scene: office, threads: 1}\n' >"$T/small.yaml"
check export-synthetic 0 "" rs --config "$T/small.yaml" --export-dataset "$T/ds" --frames 5
for f in rgb.txt depth.txt groundtruth.txt intrinsics.txt; do
  [[ -s $T/ds/$f ]] || { echo "FAIL export-synthetic: $f missing"; ((fails++)); }
done
n_gt=$(grep -vc '^#' "$T/ds/groundtruth.txt")
n_rgb=$(ls "$T/ds/rgb" | wc -l)
[[ $n_gt -eq 5 && $n_rgb -eq 5 ]] || { echo "FAIL export-synthetic: $n_gt poses, $n_rgb images, want 5"; ((fails++)); }
grep -q '^160 120 ' "$T/ds/intrinsics.txt" || { echo "FAIL export-synthetic: intrinsics.txt is not 160x120"; ((fails++)); }

# The export reads back through --source tum (and re-exports identically sized data).
check reexport-tum 0 "" rs --source tum --path "$T/ds" --export-dataset "$T/ds2" --frames 100
[[ $(ls "$T/ds2/depth" | wc -l) -eq 5 ]] || { echo "FAIL reexport-tum: want 5 depth images"; ((fails++)); }
cmp -s "$T/ds/groundtruth.txt" "$T/ds2/groundtruth.txt" || { echo "FAIL reexport-tum: ground truth changed"; ((fails++)); }

if [[ -d $DATA/redkitchen ]]; then
  check export-redkitchen 0 "" rs --source frames --path "$DATA/redkitchen" --export-dataset "$T/rk" --frames 3
  [[ $(grep -vc '^#' "$T/rk/groundtruth.txt") -eq 3 ]] || { echo "FAIL export-redkitchen: want 3 poses"; ((fails++)); }
elif [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]]; then
  echo "FAIL: required test data missing: $DATA/redkitchen"; ((fails++))
else
  echo "SKIP export-redkitchen: test data missing: $DATA/redkitchen"
fi

check export-klg 0 "" rs --config "$T/small.yaml" --export-klg "$T/s.klg" --frames 4
[[ $(stat -c %s "$T/s.klg") -gt 1000 ]] || { echo "FAIL export-klg: log too small"; ((fails++)); }
printf 'source:\n  type: klg\n  path: %s\n  width: 160\n  height: 120\n' "$T/s.klg" >"$T/klg.yaml"
check klg-to-tum 0 "" rs --config "$T/klg.yaml" --export-dataset "$T/fromklg" --frames 10
[[ $(ls "$T/fromklg/depth" | wc -l) -eq 4 ]] || { echo "FAIL klg-to-tum: want 4 depth images"; ((fails++)); }
check klg-wrong-size 2 "is source.width x height = 640x480 right?" rs --source klg --path "$T/s.klg" --export-dataset "$T/x0" --frames 1
# --export-trajectory with ICP tracking: fuses the source once as fast as it goes, writes one TUM
# pose ("t tx ty tz qx qy qz qw") per frame, exits 0 and says how many frames a second it processed.
printf 'source:\n  width: 320\n  height: 240\n  synthetic: {scene: living_room, threads: 1}\n' >"$T/traj.yaml"
"$BIN/remote_server" --config "$T/traj.yaml" --track icp --export-trajectory "$T/traj.txt" --frames 6 >"$T/traj.out" 2>&1
rc=$?
if [[ $rc -ne 0 ]]; then
  bad "export-trajectory: exit $rc: $(tail -3 "$T/traj.out")"
else
  poses=$(grep -vc '^#' "$T/traj.txt")
  well=$(grep -v '^#' "$T/traj.txt" | awk 'NF == 8 && ($5*$5 + $6*$6 + $7*$7 + $8*$8 - 1)^2 < 1e-8' | wc -l)
  [[ $poses -eq 6 && $well -eq 6 ]] && ok "export-trajectory: 6 TUM poses" \
    || bad "export-trajectory: $poses poses, $well of them 8 fields with a unit quaternion, want 6"
  grep -Eq "fusion: 6 frames in [0-9.]+ s \([0-9]+\.[0-9] frames/s[^)]*\).*track icp" "$T/traj.out" \
    && ok "export-trajectory: frames per second printed" \
    || bad "export-trajectory: no 'fusion: 6 frames in S s (F frames/s ...) ... track icp' line: $(grep fusion "$T/traj.out")"
fi

check no-frames 2 "--frames: required with --export-dataset" rs --export-dataset "$T/x1"
check zero-frames 2 "--frames: must be >= 1" rs --export-dataset "$T/x2" --frames 0
check bad-source 2 "--source: unknown source type 'webcam'" rs --source webcam --export-dataset "$T/x3" --frames 1
check bad-scene 2 "--scene: unknown synthetic scene 'moon'" rs --scene moon --export-dataset "$T/x4" --frames 1
check no-path 2 "source.path: required for source type 'frames'" rs --source frames --export-dataset "$T/x5" --frames 1
check missing-dir 2 "/nonexistent/ds: no such directory" rs --source tum --path /nonexistent/ds --export-dataset "$T/x6" --frames 1
printf 'source:\n  type: synthetic\n  colour: red\n' >"$T/bad.yaml"
check unknown-key 2 "$T/bad.yaml: unknown key 'source.colour'" rs --config "$T/bad.yaml" --export-dataset "$T/x7" --frames 1
check missing-config 2 "/nonexistent/server.yaml: config file not found" rs --config /nonexistent/server.yaml --export-dataset "$T/x8" --frames 1
check existing-dataset 2 "already holds a dataset" rs --config "$T/small.yaml" --export-dataset "$T/ds" --frames 1
check example-config 0 "" rs --config "$SRC/config/server.yaml" --export-dataset "$T/ex" --frames 1

summary

#!/usr/bin/env bash
# The one-shot command-line contract on the real binaries: exit 0 and complete output for good
# input; exit 2 and one error line naming the file/option for bad input, with no stats.json left;
# the settings from the daemon's config path (--config, --set).
set -u
BIN=$1 SRC=$2 DATA=$3
source "$(dirname "$0")/lib.sh"
MAP=$DATA/pcl/office1.pcd
need_data "$MAP"
once() { "$BIN/remote_server" --once --log-level warn "$@"; }
P=$SRC/config/profiles

check good-F2 0 "" once --map "$MAP" --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/ok" --dump-pcd
for f in stats.json region_0.bin region_4.bin region_0.pcd all.pcd; do
  [[ -s $T/ok/$f ]] || { echo "FAIL good-F2: $f missing"; ((fails++)); }
done
check decode 0 "" "$BIN/operator_client" --decode "$T/ok" --reference "$MAP" --metrics-out "$T/m.json" --log-level warn
grep -q '"psnr_vd_db"' "$T/m.json" && grep -q '"psnr_d1_db"' "$T/m.json" && grep -q '"psnr_y_db"' "$T/m.json" || { echo "FAIL decode: PSNRs missing"; ((fails++)); }
grep -q '"codec": "fovea"' "$T/ok/stats.json" || { echo "FAIL good-F2: F2 does not default to the fovea codec"; ((fails++)); }

# Bad input: one clear error line, exit 2, and no stats.json passed off as a result.
printf 'not a pcd\n' >"$T/bad.pcd"
check corrupt-map 2 "$T/bad.pcd" once --map "$T/bad.pcd" --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b1"
head -c 300000 "$MAP" >"$T/short.pcd"
check truncated-map 2 "$T/short.pcd: PCD file is truncated" once --map "$T/short.pcd" --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b9"
head -c 100 "$MAP" >"$T/headonly.pcd"
check header-only-map 2 "$T/headonly.pcd" once --map "$T/headonly.pcd" --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b10"
printf 'ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n' >"$T/bad.ply"
check corrupt-ply 2 "$T/bad.ply" once --map "$T/bad.ply" --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b11"
check missing-map 2 "/nonexistent.pcd: no such file" once --map /nonexistent.pcd --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b2"
{ cat "$P/F2.yaml"; echo "speed: 3"; } >"$T/unknown.yaml"
check unknown-key 2 "unknown key 'speed'" once --map "$MAP" --profile "$T/unknown.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b3"
sed 's/\[5, 8\]/[5, 4]/' "$P/F2.yaml" >"$T/nonincr.yaml"
check non-increasing 2 "must be increasing" once --map "$MAP" --profile "$T/nonincr.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b4"
sed 's/\[0, 5\]/[-1, 5]/' "$P/F2.yaml" >"$T/neg.yaml"
check negative-ecc 2 "non-negative" once --map "$MAP" --profile "$T/neg.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b5"
check zero-gaze 2 "--gaze" once --map "$MAP" --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,0 --dump "$T/b6"
check bad-eye 2 "--eye" once --map "$MAP" --profile "$P/F2.yaml" --eye 0,x,0 --gaze 0,0,1 --dump "$T/b7"
check unknown-codec 2 "unknown codec 'zip'" once --map "$MAP" --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b8" --codec zip
for d in b1 b2 b3 b4 b5 b6 b7 b8 b9 b10 b11; do [[ -e $T/$d/stats.json ]] && { echo "FAIL: $d has a stats.json"; ((fails++)); }; done

cp -r "$T/ok" "$T/trunc"; truncate -s -5 "$T/trunc/region_2.bin"
check truncated-region 2 "region_2.bin" "$BIN/operator_client" --decode "$T/trunc" --metrics-out "$T/t.json"
[[ -e $T/t.json ]] && { echo "FAIL truncated-region: metrics written"; ((fails++)); }
check codec-override 0 "" once --map "$MAP" --profile "$P/F1.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/ov" --codec pcl_octree:profile=LOW_RES_ONLINE_COMPRESSION_WITH_COLOR
grep -q '"codec": "pcl_octree"' "$T/ov/stats.json" || { echo "FAIL codec-override: stats.json does not name pcl_octree"; ((fails++)); }

# Every codec through the one-shot override and back through the decoder.
for spec in raw fovea:step_m=0.001,color_bits=8 fovea:step_m=0.005,color_bits=5,merge=true draco:quantization_bits=11,speed=7 \
            pcl_octree:profile=MED_RES_ONLINE_COMPRESSION_WITH_COLOR; do
  d=$T/codec_${spec%%:*}_$RANDOM
  check "once-$spec" 0 "" once --map "$MAP" --profile "$P/F3.yaml" --eye 0,0,0 --gaze 0.1,0.05,1 --dump "$d" --codec "$spec"
  grep -q "\"codec\": \"${spec%%:*}\"" "$d/stats.json" || { echo "FAIL once-$spec: stats.json does not name ${spec%%:*}"; ((fails++)); }
  grep -q '"encode_ms"' "$d/stats.json" || { echo "FAIL once-$spec: no encode_ms"; ((fails++)); }
  check "decode-$spec" 0 "" "$BIN/operator_client" --decode "$d" --reference "$MAP" --metrics-out "$d/m.json" --log-level warn
  grep -q '"psnr_y_db"' "$d/m.json" || { echo "FAIL decode-$spec: no psnr_y_db"; ((fails++)); }
done
check bad-codec-setting 2 "--codec: codec 'fovea' setting 'color_bits'" once --map "$MAP" --profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/b12" --codec fovea:color_bits=9
[[ -e $T/b12/stats.json ]] && { echo "FAIL: b12 has a stats.json"; ((fails++)); }

# --once reads the daemon's config path: the file (--config), every --set key it uses, --map = map.path;
# --codec and --gaze-hit-radius, when given, win over pipeline.codec and pipeline.gaze_hit_radius_m.
named() {  # name, dump directory, what stats.json must hold
  if grep -qF -- "$3" "$2/stats.json" 2>/dev/null; then ok "$1: $3"; else bad "$1: stats.json lacks '$3'"; fi
}
args=(--profile "$P/F2.yaml" --eye 0,0,0 --gaze 0,0,1)
check set-codec 0 "" once --map "$MAP" "${args[@]}" --dump "$T/s1" --set pipeline.codec=raw
named set-codec "$T/s1" '"codec": "raw"'
check set-map 0 "" once --set "map.path=$MAP" "${args[@]}" --dump "$T/s2" --set pipeline.sampling=lod
named set-map "$T/s2" "\"map\": \"$MAP\""
named set-map "$T/s2" '"sampling": "lod"'
printf 'pipeline: {codec: "raw", sampling: lod, encode_threads: 1}\n' >"$T/once.yaml"
check config-file 0 "" once --config "$T/once.yaml" --map "$MAP" "${args[@]}" --dump "$T/s3" --codec draco
named config-file "$T/s3" '"codec": "draco"'
named config-file "$T/s3" '"sampling": "lod"'
check set-log-level 0 "" "$BIN/remote_server" --once --map "$MAP" "${args[@]}" --dump "$T/s4" --set logging.level=warn
grep -q "once:" "$T/out" "$T/err" && bad "set-log-level: logging.level=warn still logs at info: $(cat "$T/err")" || ok "set-log-level: quiet"
check debug-log 0 "" "$BIN/remote_server" --once --map "$MAP" "${args[@]}" --dump "$T/s5" --set pipeline.encode_threads=3 --log-level debug
grep -qF "pipeline.encode_threads: 3" "$T/err" "$T/out" && ok "debug-log: the keys --once uses" || bad "debug-log: no 'pipeline.encode_threads: 3': $(cat "$T/err")"
check info-log 0 "" "$BIN/remote_server" --once --map "$MAP" "${args[@]}" --dump "$T/s6"
[[ $(grep -c . "$T/err") -eq 1 ]] && grep -q "once:" "$T/err" && ok "info-log: the result line only" || bad "info-log: $(cat "$T/err")"
check bad-set-threads 2 "--set: key 'pipeline.encode_threads' must be in 1..64" once --map "$MAP" "${args[@]}" --dump "$T/b13" --set pipeline.encode_threads=0
check bad-set-radius 2 "--set: key 'pipeline.gaze_hit_radius_m' must be > 0" once --map "$MAP" "${args[@]}" --dump "$T/b14" --set pipeline.gaze_hit_radius_m=0
check bad-set-codec 2 "pipeline.codec: unknown codec 'zip'" once --map "$MAP" "${args[@]}" --dump "$T/b15" --set pipeline.codec=zip
check no-map 2 "--map: required with --once" once "${args[@]}" --dump "$T/b16"
for d in b13 b14 b15 b16; do [[ -e $T/$d/stats.json ]] && { echo "FAIL: $d has a stats.json"; ((fails++)); }; done

summary

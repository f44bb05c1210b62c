#!/usr/bin/env bash
# One config path (issue 15, defects 2 and 3), on the real binaries:
#  - `--set` reaches every section of server.yaml, source.* and fusion.* included: each value set is
#    the one in the start-up log (a few keys per section); --help-config lists fusion.* too;
#  - without --config the profiles are found (next to the config file, installed, or the source
#    tree's config/profiles above the binary); with none anywhere: exit 2 and one line listing
#    where it looked.
#  - the same for operator_client's sections.
#   config_cli_test.sh BIN_DIR SOURCE_DIR     (ports 23100, 23210-23239)
set -u
BIN=$1 SRC=$2
source "$(dirname "$0")/lib.sh"

# Starts a daemon with its log in $T/$1.log, waits for the line $2 (at most 30 s), then stops it.
run_until() {
  local name=$1 needle=$2; shift 2
  "$@" >"$T/$name.log" 2>&1 &
  local pid=$!
  pids+=("$pid")
  for _ in $(seq 300); do
    grep -qF -- "$needle" "$T/$name.log" && break
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.1
  done
  kill "$pid" 2>/dev/null
  wait "$pid" 2>/dev/null
}
logged() {  # name, line expected in the log
  if grep -qF -- "$2" "$T/$1.log"; then ok "$1: '$2'"; else bad "$1: log lacks '$2': $(grep -E 'source|fusion|server\.|pipeline\.|robot\.' "$T/$1.log" | head -40)"; fi
}

cd "$T"  # no ./profiles here: the server must find them itself

# Defect 3: every section's keys through --set (no config file at all).
run_until live "serving" "$BIN/remote_server" --port 23210 --log-level info \
  --set source.type=synthetic --set source.rate_hz=12 --set source.width=320 --set source.height=240 \
  --set source.synthetic.scene=office --set source.synthetic.seed=7 \
  --set fusion.max_surfels=123456 --set fusion.track=icp --set fusion.max_depth_m=3.5 \
  --set fusion.scale=3 --set fusion.merge_normal_deg=20 --set fusion.index_supersample=2 \
  --set server.max_operators=3 --set server.name=cfgtest --set pipeline.frame_rate_hz=20 \
  --set pipeline.encode_threads=1 --set robot.enabled=false --set robot.state_rate_hz=50
logged live "source.rate_hz = 12"
logged live "source.width x height = 320 x 240"
logged live "source.synthetic = scene office, seed 7"
logged live "fusion.max_surfels: 123456"
logged live "fusion.track: icp"
logged live "fusion.max_depth_m: 3.5"
logged live "fusion.scale: 3"
logged live "fusion.merge_normal_deg: 20"
logged live "fusion.index_supersample: 2"
logged live "server.max_operators: 3"
logged live "server.name: cfgtest"
logged live "pipeline.frame_rate_hz: 20"
logged live "pipeline.encode_threads: 1"
logged live "robot.enabled: false"
logged live "robot.state_rate_hz: 50"

# The same keys from a config file, one overridden by --set: the file's values and the override.
cat >"$T/server.yaml" <<YAML
server: {port: 23220, max_operators: 2}
pipeline: {profiles_dir: $SRC/config/profiles}
source: {type: synthetic, rate_hz: 9, synthetic: {scene: balloon}}
fusion: {max_surfels: 5000, track: gt, raycaster_rate_hz: 2}
robot: {enabled: false}
YAML
run_until file "serving" "$BIN/remote_server" --config "$T/server.yaml" --log-level info --set fusion.max_surfels=7000 --set source.rate_hz=11
logged file "source.rate_hz = 11"
logged file "source.synthetic = scene balloon"
logged file "fusion.max_surfels: 7000"
logged file "server.max_operators: 2"
# The obsolete fusion.raycaster_rate_hz still loads, with a warning, and only where it is given.
logged file "$T/server.yaml: key 'fusion.raycaster_rate_hz' is obsolete and ignored"
grep -q "raycaster_rate_hz" "$T/live.log" && bad "live: warns of raycaster_rate_hz, which it was not given" || ok "live: no obsolete-key warning"

# Defect 2: no --config: the source tree's profiles, found from the binary's location.
logged live "pipeline.profiles_dir: $SRC/config/profiles"
logged live "serving: control on 127.0.0.1:23210"

# Profiles next to the config file win.
mkdir -p "$T/cfgdir/profiles" && cp "$SRC"/config/profiles/*.yaml "$T/cfgdir/profiles/"
printf 'server: {port: 23225}\nrobot: {enabled: false}\nmap: {path: %s}\n' "$T/none.pcd" >"$T/cfgdir/server.yaml"
python3 - "$T/none.pcd" <<'PY'
import sys
with open(sys.argv[1], "w") as f:
    f.write("VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n0 0 1\n0.1 0 1\n0 0.1 1\n")
PY
run_until nextto "serving" "$BIN/remote_server" --config "$T/cfgdir/server.yaml" --log-level info
logged nextto "pipeline.profiles_dir: $T/cfgdir/profiles"

# Nowhere: a copy of the binary outside any tree, no config: exit 2, one line naming where it looked.
mkdir -p "$T/lone/bin" && cp "$BIN/remote_server" "$T/lone/bin/"
"$T/lone/bin/remote_server" --port 23230 --map "$T/none.pcd" >"$T/lone.out" 2>"$T/lone.err"
st=$?
if [[ $st -eq 2 ]] && grep -q "pipeline.profiles_dir: no profiles directory found; looked in .*$T/lone/etc/fovea/profiles.*$T/config/profiles" "$T/lone.err"; then
  ok "no profiles anywhere: exit 2, where it looked"
else
  bad "no profiles anywhere: exit $st: $(cat "$T/lone.err")"
fi

# fusion: in the key table too: --help-config lists its keys with unit and range; a bad value is one
# error naming the key (exit 2), --track included (it stands for fusion.track).
"$BIN/remote_server" --help-config >"$T/help_config.txt" 2>&1
for line in "  fusion.threads (threads, 1..64): per-pixel worker threads" "  fusion.scale (1..4): " \
            "  fusion.track (one of gt, icp): " "  fusion.max_depth_m (m, > min_depth_m): " \
            "  fusion.association_normal_deg (deg, (0, 90)): "; do
  grep -qF -- "$line" "$T/help_config.txt" && ok "help-config: '$line'" || bad "help-config lacks '$line'"
done
CHECK_TIMEOUT=20 check bad-fusion-threads 2 "--set: key 'fusion.threads' must be in 1..64" \
  "$BIN/remote_server" --port 23100 --set fusion.threads=0
CHECK_TIMEOUT=20 check bad-fusion-depth 2 "--set: key 'fusion.max_depth_m' must be > fusion.min_depth_m (4)" \
  "$BIN/remote_server" --port 23100 --set fusion.min_depth_m=4
CHECK_TIMEOUT=20 check bad-track 2 "key 'fusion.track' must be one of gt, icp" "$BIN/remote_server" --port 23100 --track magic

# operator_client: a key per section through --set, in its start-up log (no server: it exits 1).
"$BIN/operator_client" --server 127.0.0.1:23239 --duration 1 --set operator.gaze_seed=9 --set stream.decode_threads=3 \
  --set teleop.motion_scale=2.5 --set output.dump_every=7 --set handoff.texture_width=256 --set viewer.fov_y_deg=45 \
  --set viewer.eye_m=[1,2,3] --set foxglove.max_clients=5 --set logging.file=$T/client.log >"$T/client_out.log" 2>&1
for line in "operator.gaze_seed: 9" "stream.decode_threads: 3" "teleop.motion_scale: 2.5" "output.dump_every: 7" \
            "handoff.texture_width: 256" "viewer.fov_y_deg: 45" "viewer.eye_m: [1, 2, 3]" "foxglove.max_clients: 5" \
            "logging.file: $T/client.log"; do
  logged client_out "$line"
done

summary config_cli

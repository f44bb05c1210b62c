#!/usr/bin/env bash
# operator_client's sources and outputs on the real binaries, with a real server to connect to:
# a bad gaze source, controller, stats output or dump directory exits 2 with one error line naming
# the option, before streaming (issue 15, defect 1). Port 23500.
set -u
BIN=$1 SRC=$2 DATA=$3
MAP=$DATA/pcl/office1.pcd
if [[ ! -f $MAP ]]; then
  if [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]]; then echo "FAIL: required test data missing: $MAP"; exit 1; fi
  echo "SKIP: test data missing: $MAP"; exit 0
fi
T=$(mktemp -d); SERVER_PID=""
trap '[[ -n $SERVER_PID ]] && kill $SERVER_PID 2>/dev/null; rm -rf "$T"' EXIT
fails=0 passes=0
check() { # name, expected stderr substring, client options...
  local name=$1 needle=$2; shift 2
  local start=$(date +%s%N)
  timeout 20 "$BIN/operator_client" --server 127.0.0.1:23500 --duration 3 --log-level warn "$@" >"$T/out" 2>"$T/err"; local got=$?
  local ms=$(( ($(date +%s%N) - start) / 1000000 ))
  if [[ $got -ne 2 ]]; then echo "FAIL $name: exit $got, want 2; stderr: $(cat "$T/err")"; ((fails++)); return; fi
  if ! grep -qF -- "$needle" "$T/err"; then echo "FAIL $name: stderr lacks '$needle': $(cat "$T/err")"; ((fails++)); return; fi
  if [[ $(grep -c . "$T/err") -ne 1 ]]; then echo "FAIL $name: want one error line, got: $(cat "$T/err")"; ((fails++)); return; fi
  if (( ms > 2500 )); then echo "FAIL $name: took $ms ms (streamed until --duration?)"; ((fails++)); return; fi
  echo "ok   $name"; ((passes++))
}

"$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$MAP" --port 23500 --set server.listen_address=127.0.0.1 --log-level info 2>"$T/server.log" &
SERVER_PID=$!
for _ in $(seq 100); do grep -q "serving:" "$T/server.log" && break; sleep 0.1; done

check gaze-unknown "--gaze: unknown gaze source 'bogus:xyz'" --gaze bogus:xyz
check gaze-trace-missing "--gaze: " --gaze trace:/nonexistent.csv
check gaze-udp-port "--gaze: bad UDP port in 'udp:99999'" --gaze udp:99999
check controller-unknown "teleop.controller" --controller joystick
check controller-udp-port "teleop.controller: bad UDP port" --controller udp:0
check controller-trace-missing "/nonexistent-trace.csv" --controller trace:/nonexistent-trace.csv
check stats-out "output.stats_out: cannot open '/nonexistent-dir/stats.jsonl'" --stats-out /nonexistent-dir/stats.jsonl
touch "$T/file"
check dump-dir "output.dump_pcd_dir: cannot create dump directory" --dump-pcd "$T/file/sub"

# And a good run still streams and exits 0.
timeout 20 "$BIN/operator_client" --server 127.0.0.1:23500 --duration 2 --stats-out "$T/stats.jsonl" --log-level warn 2>"$T/client.err"; rc=$?
frames=$(tail -1 "$T/stats.jsonl" 2>/dev/null | python3 -c 'import json,sys; print(json.load(sys.stdin)["frames"])' 2>/dev/null || echo 0)
(( rc == 0 && frames >= 10 )) && { echo "ok   good-run ($frames frames)"; ((passes++)); } || { echo "FAIL good-run: exit $rc, $frames frames: $(cat "$T/client.err")"; ((fails++)); }

echo "$passes passed, $fails failed"
[[ $fails -eq 0 ]]

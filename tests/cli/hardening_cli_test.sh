#!/usr/bin/env bash
# Issue 13 on the real binaries: bad options and config values exit 2 with one line naming them,
# a PLY that declares more than it holds fails at once, and SIGHUP (systemd's ExecReload) reloads
# the profiles of a serving remote_server without ending it. Ports 26200-26207.
set -u
BIN=$1 SRC=$2 DATA=$3
source "$(dirname "$0")/lib.sh"
MAP=$DATA/pcl/office1.pcd
need_data "$MAP"
CHECK_TIMEOUT=20

check server-log-level 2 "--log-level: 'bogus'" "$BIN/remote_server" --map "$MAP" --port 26200 --log-level bogus
check client-log-level 2 "--log-level: 'bogus'" "$BIN/operator_client" --server 127.0.0.1:26200 --log-level bogus
check listen-address 2 "'server.listen_address'" "$BIN/remote_server" --map "$MAP" --port 26200 --set server.listen_address=not-an-ip
check client-port 2 "'operator.server'" "$BIN/operator_client" --server 127.0.0.1:99999 --duration 1
printf 'ply\nformat binary_little_endian 1.0\nelement vertex 300000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n' >"$T/huge.ply"
head -c 135 /dev/zero >>"$T/huge.ply"; truncate -s 135 "$T/huge.ply"
start=$(date +%s%N)
check huge-ply 2 "$T/huge.ply: PLY file is truncated" "$BIN/remote_server" --once --map "$T/huge.ply" --profile "$SRC/config/profiles/F2.yaml" --eye 0,0,0 --gaze 0,0,1 --dump "$T/d"
ms=$(( ($(date +%s%N) - start) / 1000000 ))
if (( ms > 3000 )); then echo "FAIL huge-ply: took $ms ms"; ((fails++)); fi

# SIGHUP three times: still serving (a client streams after it), then SIGTERM ends it with 0.
"$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$MAP" --port 26200 --set server.listen_address=127.0.0.1 --log-level info 2>"$T/server.log" &
SERVER_PID=$!; pids+=("$SERVER_PID")
for _ in $(seq 50); do grep -q "serving:" "$T/server.log" && break; sleep 0.1; done
for _ in 1 2 3; do kill -HUP $SERVER_PID; sleep 0.2; done
if kill -0 $SERVER_PID 2>/dev/null; then echo "ok   sighup-alive"; ((passes++)); else echo "FAIL sighup-alive: the server died: $(tail -3 "$T/server.log")"; ((fails++)); fi
[[ $(grep -c "profiles reloaded" "$T/server.log") -eq 3 ]] && { echo "ok   sighup-reloads"; ((passes++)); } || { echo "FAIL sighup-reloads: $(grep -c 'profiles reloaded' "$T/server.log") reloads logged"; ((fails++)); }
timeout 20 "$BIN/operator_client" --server 127.0.0.1:26200 --duration 2 --stats-out "$T/stats.jsonl" --log-level warn 2>"$T/client.err"
frames=$(tail -1 "$T/stats.jsonl" 2>/dev/null | python3 -c 'import json,sys; print(json.load(sys.stdin)["frames"])' 2>/dev/null || echo 0)
(( frames >= 10 )) && { echo "ok   sighup-streams ($frames frames)"; ((passes++)); } || { echo "FAIL sighup-streams: $frames frames"; ((fails++)); }
kill -TERM $SERVER_PID; wait $SERVER_PID; rc=$?
[[ $rc -eq 0 ]] && { echo "ok   sigterm-exit-0"; ((passes++)); } || { echo "FAIL sigterm-exit-0: exit $rc"; ((fails++)); }

summary

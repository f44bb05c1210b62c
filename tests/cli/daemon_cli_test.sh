#!/usr/bin/env bash
# The daemons' command-line contract on the real binaries, over real sockets on loopback:
#  - every tool: --help exits 0, --version prints "NAME VERSION (git COMMIT)";
#  - safe by default: no auth key = loopback only, said at start; another listen address needs
#    server.allow_unauthenticated_remote: true (warned) or it is exit 2 with one line naming the key;
#  - honest exits: a client run that received no frame exits 1 with one line saying why (no server,
#    no gaze samples, refused by a full server); a silent UDP gaze source is a warning at the default
#    level; the handoff reader gives up with exit 1 and a message;
#  - progress: at the default level the server and the client print a human line every
#    progress_interval_s, the client a summary line at the end, and no JSON on the console.
#   daemon_cli_test.sh BIN_DIR SOURCE_DIR VERSION
set -u
BIN=$1 SRC=$2 VERSION=$3
source "$(dirname "$0")/lib.sh"
# This test's check (not lib.sh's): log lines are allowed, one line from the program itself says why.
check() {  # name, expected status, expected stderr substring, command...
  local name=$1 want=$2 needle=$3; shift 3
  "$@" >"$T/out" 2>"$T/err"; local got=$?
  if [[ $got -ne $want ]]; then bad "$name: exit $got, want $want; stderr: $(tail -3 "$T/err")"; return; fi
  if [[ -n $needle ]] && ! grep -qF -- "$needle" "$T/err"; then bad "$name: stderr lacks '$needle': $(tail -3 "$T/err")"; return; fi
  # Besides the log lines, exactly one line from the program itself ("PROGRAM: ...") says why.
  if [[ $want -ne 0 && $want -ne 124 ]] && [[ $(grep -Ec "^[a-z_]+: " "$T/err") -ne 1 ]]; then
    bad "$name: want one line saying why, got: $(grep -E "^[a-z_]+: " "$T/err")"; return
  fi
  ok "$name"
}
wait_port() { for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/"$1") 2>/dev/null && return 0; sleep 0.1; done; return 1; }

# A small map, so that the server starts at once.
python3 - "$T/map.pcd" <<'PY'
import random, sys
random.seed(1); n = 3000
with open(sys.argv[1], "w") as f:
    f.write("VERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH %d\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA ascii\n" % (n, n))
    for _ in range(n):
        f.write("%.4f %.4f %.4f 4.2108e+06\n" % (random.uniform(-1, 1), random.uniform(-1, 1), random.uniform(1.5, 3)))
PY
SERVER=("$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$T/map.pcd")

# --help and --version of every tool.
commit=$(git -C "$SRC" rev-parse --short=12 HEAD 2>/dev/null || echo unknown)
for tool in remote_server operator_client fovea_handoff_reader; do
  "$BIN/$tool" --help >"$T/help" 2>&1 && grep -qi "usage" "$T/help" && ok "$tool --help" || bad "$tool --help: $(head -3 "$T/help")"
  v=$("$BIN/$tool" --version 2>&1); rc=$?
  [[ $rc -eq 0 && $v =~ ^$tool\ $VERSION\ \(git\ [0-9a-f]{12}(-dirty)?\)$ ]] && ok "$tool --version: $v" || bad "$tool --version: '$v' (exit $rc)"
  [[ $commit == unknown || $v == *"git $commit"* ]] || echo "note: $tool built at another commit than HEAD $commit: $v"
done
"$BIN/remote_server" --help | grep -q "gaze-hit-radius arg (=0.005)" && ok "help shows 0.005, not 0.00499999989" || bad "gaze-hit-radius default"

# Safe by default.
"${SERVER[@]}" --port 25500 >"$T/s_default.log" 2>&1 &
pids+=($!)
wait_port 25500 && ok "default: serving" || bad "default: server did not listen: $(tail -3 "$T/s_default.log")"
grep -q "\[info\] no authentication: listening on loopback (127.0.0.1) only" "$T/s_default.log" && ok "default: says loopback only" \
  || bad "default: no loopback-only line: $(grep -i auth "$T/s_default.log")"
grep -q "control on 127.0.0.1:25500" "$T/s_default.log" && ok "default: listens on 127.0.0.1" || bad "default: listen address"
check open-without-auth 2 "server.allow_unauthenticated_remote: true" "${SERVER[@]}" --port 25510 --set server.listen_address=0.0.0.0
grep -q "listen_address" "$T/err" || bad "open-without-auth: the error does not name listen_address"
"${SERVER[@]}" --port 25510 --set server.listen_address=0.0.0.0 --set server.allow_unauthenticated_remote=true >"$T/s_open.log" 2>&1 &
pids+=($!)
wait_port 25510 && grep -q "\[warning\] no authentication on 0.0.0.0" "$T/s_open.log" && ok "open with allow_unauthenticated_remote: warned" \
  || bad "open with allow_unauthenticated_remote: $(tail -3 "$T/s_open.log")"
printf 'fovea-test-key-0123456789abcdef\n' >"$T/key" && chmod 600 "$T/key"
check open-with-key-starts 124 "" timeout 2 "${SERVER[@]}" --port 25520 --set server.listen_address=0.0.0.0 --set "server.auth_key_file=$T/key"
grep -q "authenticate with the pre-shared key" "$T/err" && ok "open with a key: says so" || bad "open with a key: $(grep -i auth "$T/err" | tail -2)"

# Honest exits.
check no-server 1 "no frame received: never connected to 127.0.0.1:25530 (cannot connect" \
  "$BIN/operator_client" --server 127.0.0.1:25530 --duration 1.5
check no-gaze 1 "no frame received: connected to 127.0.0.1:25500, but the gaze source udp:25531 gave no sample" \
  "$BIN/operator_client" --server 127.0.0.1:25500 --gaze udp:25531 --duration 4
grep -q "\[warning\] gaze udp:25531 (is the eye tracker sending FVGZ datagrams there?): no sample yet for 3 s" "$T/err" \
  && ok "no-gaze: silent gaze source warned at the default level" || bad "no-gaze: no silence warning: $(grep -i gaze "$T/err" | tail -3)"
"${SERVER[@]}" --port 25540 --set server.max_operators=1 >"$T/s_full.log" 2>&1 &
pids+=($!)
wait_port 25540
"$BIN/operator_client" --server 127.0.0.1:25540 --duration 6 --log-level warn >/dev/null 2>&1 &
pids+=($!)
sleep 1.5
check refused 1 "no frame received: refused by 127.0.0.1:25540: server full" "$BIN/operator_client" --server 127.0.0.1:25540 --duration 2
check reader-no-segment 1 "is \`operator_client --handoff shm:fovea_nosuch_$$\` running?" \
  "$BIN/fovea_handoff_reader" "fovea_nosuch_$$" --frames 2 --timeout-s 1
check reader-bad-option 2 "unknown option --bogus" "$BIN/fovea_handoff_reader" seg --bogus 1

# Progress lines at the default level.
check progress 0 "" "$BIN/operator_client" --server 127.0.0.1:25500 --duration 3.5 --set output.progress_interval_s=1 \
  --stats-out "$T/stats.jsonl"
grep -Eq "\[info\] F2 [0-9.]+ fps, m2p p50 [0-9.]+ ms p99 [0-9.]+ ms, [0-9.]+ MB/s, [0-9]+% complete, [0-9]+ points; robot: " "$T/err" \
  && ok "client: progress line" || bad "client: no progress line: $(tail -4 "$T/err")"
grep -Eq "\[info\] run: [1-9][0-9]* frames in [0-9.]+ s" "$T/err" && ok "client: summary line" || bad "client: no summary line"
grep -q "{\"" "$T/err" && bad "client: JSON on the console at the default level" || ok "client: no JSON on the console"
[[ $(grep -c '"summary":true' "$T/stats.jsonl") -eq 1 && $(wc -l <"$T/stats.jsonl") -ge 3 ]] && ok "client: JSON lines in --stats-out" \
  || bad "client: --stats-out: $(wc -l <"$T/stats.jsonl") lines"
kill "${pids[0]}"; wait "${pids[0]}" 2>/dev/null
"${SERVER[@]}" --port 25500 --set pipeline.progress_interval_s=1 >"$T/s_progress.log" 2>&1 &
pids+=($!)
wait_port 25500
"$BIN/operator_client" --server 127.0.0.1:25500 --duration 3 --name op7 --log-level warn >/dev/null 2>&1
grep -Eq "\[info\] 1 operator \('?op7'? F2 [0-9.]+ fps\), [0-9.]+ MB/s; map: static, 3000 points" "$T/s_progress.log" \
  && ok "server: progress line" || bad "server: no progress line: $(tail -3 "$T/s_progress.log")"
summary

#!/usr/bin/env bash
# TLS on the real daemons, with real openssl (ports 22200-22299):
#  - openssl s_client with the operator's certificate completes the handshake on the control port
#    and on a region port and verifies the chain (return code 0);
#  - without a client certificate, with one from another CA, an expired one or one not on the
#    allow-list, the server refuses and logs the peer and the reason; a plaintext client is refused;
#  - a TLS operator_client streams F2 (frames delivered); one that expects another server name refuses
#    the server; a key file readable by others stops either daemon at start (exit 2, naming the file).
#   tls_daemon_test.sh BIN_DIR SOURCE_DIR
set -u
BIN=$1 SRC=$2
T=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; wait 2>/dev/null; rm -rf "$T"; }
trap cleanup EXIT
fails=0 passes=0
ok() { echo "ok   $*"; passes=$((passes + 1)); }
bad() { echo "FAIL $*"; fails=$((fails + 1)); }
wait_port() { for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/"$1") 2>/dev/null && return 0; sleep 0.1; done; return 1; }
# wait_log FILE PATTERN: up to 5 s for an extended regex to appear in FILE.
wait_log() { for _ in $(seq 50); do grep -Eq -- "$2" "$1" && return 0; sleep 0.1; done; return 1; }

"$SRC/scripts/make_certs.sh" "$T/site" 127.0.0.1 >/dev/null || { echo "FAIL make_certs.sh"; exit 1; }
"$SRC/scripts/make_certs.sh" --operator mallory "$T/site" >/dev/null
"$SRC/scripts/make_certs.sh" "$T/other" 127.0.0.1 >/dev/null
(cd "$T/site" && openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out expired.key 2>/dev/null && chmod 600 expired.key &&
  openssl req -new -key expired.key -subj /CN=operator -out expired.csr &&
  printf 'extendedKeyUsage=clientAuth\nsubjectAltName=DNS:operator\n' >expired.ext &&
  openssl x509 -req -in expired.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days -1 -extfile expired.ext -out expired.pem 2>/dev/null)

python3 - "$T/map.pcd" <<'PY'
import random, sys
random.seed(1); n = 3000
with open(sys.argv[1], "w") as f:
    f.write("VERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH %d\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA ascii\n" % (n, n))
    for _ in range(n):
        f.write("%.4f %.4f %.4f 4.2108e+06\n" % (random.uniform(-1, 1), random.uniform(-1, 1), random.uniform(1.5, 3)))
PY
S=$T/site
SERVER_TLS=(--set "tls.ca_file=$S/ca.pem" --set "tls.cert_file=$S/server.pem" --set "tls.key_file=$S/server.key"
            --set "tls.allowed_operators=[operator]")
client_tls() {  # DIR NAME: the operator's TLS keys with DIR/NAME.pem, trusting the site CA
  echo --set "tls.ca_file=$S/ca.pem" --set "tls.cert_file=$1/$2.pem" --set "tls.key_file=$1/$2.key"
}
SERVER=("$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$T/map.pcd" "${SERVER_TLS[@]}")

"${SERVER[@]}" --port 22200 >"$T/server.log" 2>&1 &
pids+=($!)
wait_port 22200 && ok "TLS server: listening" || { bad "TLS server did not start: $(tail -3 "$T/server.log")"; exit 1; }
grep -q "tls: TLS 1.3, mutual" "$T/server.log" && ok "TLS server: says so at start" || bad "no TLS line at start: $(grep -i tls "$T/server.log" | head -3)"

# s_client PORT ARGS...: TLS 1.3 against 127.0.0.1:PORT trusting the site CA, stdin open for 1 s.
s_client() {
  local port=$1; shift
  sleep 1 | openssl s_client -connect 127.0.0.1:"$port" -tls1_3 -CAfile "$S/ca.pem" -verify_return_error "$@" >"$T/s_client.out" 2>&1
}
for port in 22200 22201; do
  s_client $port -cert "$S/operator.pem" -key "$S/operator.key"; rc=$?
  if [[ $rc -eq 0 ]] && grep -q "Verify return code: 0 (ok)" "$T/s_client.out" && grep -q "TLSv1.3" "$T/s_client.out"; then
    ok "s_client with the operator certificate on port $port: handshake, chain verified (rc 0)"
  else
    bad "s_client on port $port: rc $rc: $(grep -E "Verify|error|alert" "$T/s_client.out" | head -3)"
  fi
done

refused() {  # NAME REASON S_CLIENT_ARGS...: s_client fails, the server logs peer and reason
  local name=$1 reason=$2; shift 2
  local before; before=$(grep -c "tls: refused" "$T/server.log")
  s_client 22200 "$@"; local rc=$?
  if [[ $rc -eq 0 ]]; then bad "$name: s_client rc 0: $(grep -E "alert|error" "$T/s_client.out" | head -2)"; return; fi
  if wait_log "$T/server.log" "tls: refused 127\.0\.0\.1:[0-9]+ on the control port: $reason" &&
     [[ $(grep -c "tls: refused" "$T/server.log") -gt $before ]]; then
    ok "$name: refused, logged: $(grep "tls: refused" "$T/server.log" | tail -1 | sed 's/.*tls: refused/refused/')"
  else
    bad "$name: no refusal logged with '$reason': $(grep "tls:" "$T/server.log" | tail -2)"
  fi
}
refused "no client certificate" "no certificate"
refused "another CA's certificate" "untrusted" -cert "$T/other/operator.pem" -key "$T/other/operator.key"
refused "expired certificate" "expired" -cert "$S/expired.pem" -key "$S/expired.key"
refused "not on the allow-list" "not allowed: certificate CN 'mallory'" -cert "$S/mallory.pem" -key "$S/mallory.key"

# A plaintext operator_client: refused before any map data.
"$BIN/operator_client" --server 127.0.0.1:22200 --duration 2 --log-level warn >"$T/plain.out" 2>"$T/plain.err"; rc=$?
[[ $rc -ne 0 ]] && ok "plaintext client: exit $rc, no frames" || bad "plaintext client exited 0"
wait_log "$T/server.log" "tls: refused 127\.0\.0\.1:[0-9]+ on the control port: not TLS" && ok "plaintext client: refused as not TLS" \
  || bad "plaintext client: no 'not TLS' refusal: $(grep "tls:" "$T/server.log" | tail -2)"
grep -q "connected: session" "$T/server.log" && bad "a refused peer got a session" || ok "no refused peer got a session"

# A TLS operator streams F2.
# shellcheck disable=SC2046
"$BIN/operator_client" --server 127.0.0.1:22200 --profile F2 --duration 4 --name op1 --gaze scripted \
  $(client_tls "$S" operator) --stats-out "$T/stats.jsonl" >"$T/client.out" 2>"$T/client.err"; rc=$?
frames=$(python3 -c 'import json,sys; print(json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])["frames"])' "$T/stats.jsonl" 2>/dev/null || echo 0)
if [[ $rc -eq 0 && $frames -gt 10 ]]; then ok "TLS client: F2 streamed, $frames frames"; else bad "TLS client: exit $rc, $frames frames: $(tail -3 "$T/client.err")"; fi
grep -q "tls: TLS 1.3, mutual" "$T/client.err" && ok "TLS client: says so at start" || bad "TLS client: no TLS line at start"
grep -Eq "operator 'op1' from 127\.0\.0\.1:[0-9]+ connected.*certificate 'operator'" "$T/server.log" && ok "server logs the operator's certificate name" \
  || bad "server: no connect line with the certificate: $(grep "op1" "$T/server.log" | head -2)"

# The client checks the server's name.
# shellcheck disable=SC2046
"$BIN/operator_client" --server 127.0.0.1:22200 --duration 2 $(client_tls "$S" operator) --set tls.server_name=robot.example \
  >"$T/wrong.out" 2>"$T/wrong.err"; rc=$?
[[ $rc -ne 0 ]] && grep -q "wrong name: certificate CN '127.0.0.1'" "$T/wrong.err" && ok "client refuses a server with another name (exit $rc)" \
  || bad "wrong server name: exit $rc: $(grep -i "tls\|name" "$T/wrong.err" | tail -2)"

# A key file readable by others stops either daemon at start, naming the file.
cp "$S/server.key" "$T/loose.key" && chmod 644 "$T/loose.key"
"$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$T/map.pcd" --port 22210 "${SERVER_TLS[@]}" \
  --set "tls.key_file=$T/loose.key" >"$T/loose.out" 2>"$T/loose.err"; rc=$?
[[ $rc -eq 2 ]] && grep -q "$T/loose.key: TLS key file (tls.key_file) is accessible by group or others" "$T/loose.err" \
  && ok "server: key file readable by others, exit 2 naming it" || bad "server loose key: exit $rc: $(tail -2 "$T/loose.err")"
# shellcheck disable=SC2046
"$BIN/operator_client" --server 127.0.0.1:22200 --duration 1 $(client_tls "$S" operator) --set "tls.key_file=$T/loose.key" \
  >"$T/loose_c.out" 2>"$T/loose_c.err"; rc=$?
[[ $rc -eq 2 ]] && grep -q "$T/loose.key: TLS key file (tls.key_file) is accessible by group or others" "$T/loose_c.err" \
  && ok "client: key file readable by others, exit 2 naming it" || bad "client loose key: exit $rc: $(tail -2 "$T/loose_c.err")"

echo "$passes passed, $fails failed"
[[ $fails -eq 0 ]]

# What the command-line tests share, sourced after `set -u` and their arguments:
#   - $T, a temporary directory, removed at exit after the processes in `pids` are stopped;
#   - ok / bad, counting passes and failures, and summary (the last line and the exit status);
#   - need_data FILE [STATUS]: skip (exit STATUS, default 0) when the test data is missing, fail
#     instead with FOVEA_REQUIRE_DATA=1;
#   - check NAME STATUS NEEDLE COMMAND...: COMMAND exits STATUS, its stderr holds NEEDLE (when not
#     empty) and, for STATUS 2 (bad input), is that one error line (under `timeout $CHECK_TIMEOUT`
#     when that is set; COMMAND is then a program, not a shell function).
T=$(mktemp -d)
pids=()
fails=0 passes=0
cli_cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; wait 2>/dev/null; rm -rf "$T"; }
trap cli_cleanup EXIT
ok() { echo "ok   $*"; passes=$((passes + 1)); }
bad() { echo "FAIL $*"; fails=$((fails + 1)); }
summary() { echo "${1:+$1: }$passes passed, $fails failed"; [[ $fails -eq 0 ]]; }

need_data() {
  [[ -f $1 ]] && return 0
  if [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]]; then echo "FAIL: required test data missing: $1"; exit 1; fi
  echo "SKIP: test data missing: $1"; exit "${2:-0}"
}

check() {
  local name=$1 want=$2 needle=$3; shift 3
  ${CHECK_TIMEOUT:+timeout "$CHECK_TIMEOUT"} "$@" >"$T/out" 2>"$T/err"; local got=$?
  if [[ $got -ne $want ]]; then bad "$name: exit $got, want $want; stderr: $(cat "$T/err")"; return; fi
  if [[ -n $needle ]] && ! grep -qF -- "$needle" "$T/err"; then bad "$name: stderr lacks '$needle': $(cat "$T/err")"; return; fi
  if [[ $want -eq 2 ]] && [[ $(grep -c . "$T/err") -ne 1 ]]; then bad "$name: want one error line, got: $(cat "$T/err")"; return; fi
  ok "$name"
}

# web_view_served NAME BIN_DIR WEB_DIR PORT BUILD_DIR: the web view's files are in WEB_DIR, and
# BIN_DIR/operator_client with --foxglove PORT --web PORT+1 and its default foxglove.web_root (no
# server needed: it serves while it reconnects) finds them there and serves each byte for byte;
# without WEB_DIR it exits 2 with one line naming WEB_DIR among the places it looked. Skipped when
# the build has no three.js (BUILD_DIR/web: npm ci not run), unless FOVEA_REQUIRE_DATA=1.
web_view_served() {
  local name=$1 bin=$2 web=$3 port=$4 f files=(index.html app.js three.module.js three.core.js three.LICENSE)
  if [[ ! -f $5/web/three.module.js && ${FOVEA_REQUIRE_DATA:-0} != 1 ]]; then
    echo "SKIP $name: the build has no three.js ($5/web: npm ci in operator_client/web): the web view is not checked"; return
  fi
  for f in "${files[@]}"; do [[ -f $web/$f ]] && ok "$name: $web/$f" || bad "$name: $web/$f not installed"; done
  "$bin/operator_client" --server 127.0.0.1:1 --foxglove "$port" --web $((port + 1)) --duration 30 --log-level info \
    >"$T/web.log" 2>&1 &
  local cpid=$!
  pids+=($cpid)
  for _ in $(seq 100); do (exec 3<>/dev/tcp/127.0.0.1/$((port + 1))) 2>/dev/null && break; sleep 0.1; done
  grep -qF "foxglove: web view from $web" "$T/web.log" && ok "$name: the client finds the web view in $web" \
    || bad "$name: the client does not serve $web: $(grep -i "web" "$T/web.log" | head -3)"
  for f in index.html app.js three.module.js three.core.js; do
    if curl -sf "http://127.0.0.1:$((port + 1))/$f" -o "$T/got" && cmp -s "$T/got" "$web/$f"; then
      ok "$name: GET /$f is the installed file"
    else
      bad "$name: GET /$f is not $web/$f"
    fi
  done
  kill -INT $cpid 2>/dev/null; wait $cpid 2>/dev/null
  local configured
  configured=$(sed -n 's/^CMAKE_INSTALL_PREFIX:PATH=//p' "$5/CMakeCache.txt")/share/fovea/web
  if [[ -d $configured ]]; then
    echo "SKIP $name: $configured exists on this machine: the client without $web is not checked"; return
  fi
  mv "$web" "$web.away"
  check "$name: --web without the page: one error naming $web" 2 "foxglove.web_root: no web view found; looked in $web" \
    "$bin/operator_client" --server 127.0.0.1:1 --foxglove "$port" --web $((port + 1)) --duration 5 --log-level warn
  mv "$web.away" "$web"
}

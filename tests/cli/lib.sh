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

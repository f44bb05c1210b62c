#!/usr/bin/env bash
# fovea_linkem on its own: a 50 Mbit/s link with 15 ms one-way delay and 1 % loss each way
# (scripts/netlink.sh); a TCP ping-pong across it must see an RTT of 2 x 15 ms (median in
# [28, 60] ms) and the emulators must have dropped some packets, but fewer than 5 %.
# Needs root (network namespaces) and fovea_linkem; skips itself otherwise.
set -u
SRC=$1
skip() { echo "SKIP: $*"; exit 0; }
[[ $(id -u) -eq 0 ]] || skip "needs root for network namespaces"
command -v ip >/dev/null && command -v tc >/dev/null || skip "iproute2 (ip, tc) not installed"
command -v iptables >/dev/null || skip "iptables not installed"
LINKEM=${FOVEA_BUILD_DIR:-$SRC/build}/bin/fovea_linkem
[[ -x $LINKEM ]] || skip "fovea_linkem not built (needs libnetfilter-queue-dev): $LINKEM"
ip netns add fovea_probe$$ 2>/dev/null || skip "cannot create network namespaces here"
ip netns del fovea_probe$$

LINK=fvself$$ PORT=27950 PROBE=$SRC/tests/net/link_probe.py
T=$(mktemp -d)
cleanup() {
  for p in $(jobs -p); do kill "$p" 2>/dev/null; done
  wait 2>/dev/null
  "$SRC/scripts/netlink.sh" down "$LINK" >/dev/null
  rm -rf "$T"
}
trap cleanup EXIT
LINK_ENV=$("$SRC/scripts/netlink.sh" up "$LINK" 50 15 1) || { echo "FAIL: scripts/netlink.sh up failed"; exit 1; }
eval "$LINK_ENV"
echo "link: $MODE"

ip netns exec "$NS_S" python3 "$PROBE" serve "$S_IP" $PORT --lifetime 50 >"$T/serve.log" 2>&1 &
for _ in $(seq 50); do grep -q ready "$T/serve.log" && break; sleep 0.1; done
ip netns exec "$NS_C" python3 "$PROBE" rtt "$S_IP" $PORT --count 40 >"$T/rtt.json" || { echo "FAIL: rtt probe failed"; exit 1; }
ip netns exec "$NS_C" python3 "$PROBE" throughput "$S_IP" $PORT --seconds 2 >"$T/tput.json" || { echo "FAIL: throughput probe failed"; exit 1; }
"$SRC/scripts/netlink.sh" down "$LINK" >"$T/counters.txt"
cat "$T/rtt.json" "$T/tput.json" "$T/counters.txt"

python3 - "$T" <<'PY'
import json, re, sys
t = sys.argv[1]
rtt = json.load(open(t + "/rtt.json"))["rtt_ms_median"]
packets = dropped = 0
for line in open(t + "/counters.txt"):
    m = re.search(r"packets (\d+) dropped (\d+)", line)
    if m:
        packets += int(m.group(1)); dropped += int(m.group(2))
loss = 100.0 * dropped / packets if packets else 0.0
print("RTT median %.1f ms (expected 30), %d of %d packets dropped (%.2f %%, expected 1)" % (rtt, dropped, packets, loss))
ok = True
if not 28 <= rtt <= 60: print("FAIL: RTT %.1f ms outside [28, 60]" % rtt); ok = False
if not (dropped > 0 and loss < 5): print("FAIL: loss %.2f %% (%d dropped) not in (0, 5) %%" % (loss, dropped)); ok = False
print("PASS" if ok else "FAILED")
sys.exit(0 if ok else 1)
PY

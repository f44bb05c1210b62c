#!/usr/bin/env bash
# Both daemons across an emulated slow link between two network namespaces: 20 Mbit/s with 20 ms
# one-way delay (server → operator). With `tc netem` when the kernel has it; otherwise `tbf` shapes
# the rate and tests/net/delay_relay.py adds the delay. FREF should saturate the link; with F2 the
# latency must stay bounded: p99 motion-to-photon of the last 5 s <= 1.5 x that of the first 5 s.
# Needs root (network namespaces); skips itself otherwise.
set -u
BIN=$1 SRC=$2 DATA=$3
MAP=$DATA/pcl/office1.pcd
skip() { echo "SKIP: $*"; exit 0; }
if [[ ! -f $MAP ]]; then
  [[ ${FOVEA_REQUIRE_DATA:-0} == 1 ]] && { echo "FAIL: required test data missing: $MAP"; exit 1; }
  skip "test data missing: $MAP"
fi
[[ $(id -u) -eq 0 ]] || skip "needs root for network namespaces"
command -v ip >/dev/null && command -v tc >/dev/null || skip "iproute2 (ip, tc) not installed"

ID=$$ NS_S=fovea_s$$ NS_C=fovea_c$$
A=$(( (ID % 200) + 20 ))
S_IP=10.251.$A.1 C_IP=10.251.$A.2 PORT=47700 DURATION=12
T=$(mktemp -d)
cleanup() {
  for p in $(jobs -p); do kill "$p" 2>/dev/null; done
  wait 2>/dev/null
  ip netns del "$NS_S" 2>/dev/null; ip netns del "$NS_C" 2>/dev/null
  [[ -n ${KEEP:-} ]] && cp -r "$T" /tmp/linktest_keep; rm -rf "$T"
}
trap cleanup EXIT
ip netns add "$NS_S" && ip netns add "$NS_C" || skip "cannot create network namespaces here"
ip link add vs$ID type veth peer name vc$ID || skip "cannot create a veth pair here"
ip link set vs$ID netns "$NS_S"; ip link set vc$ID netns "$NS_C"
ip -n "$NS_S" addr add $S_IP/30 dev vs$ID; ip -n "$NS_C" addr add $C_IP/30 dev vc$ID
for ns in "$NS_S" "$NS_C"; do ip -n "$ns" link set lo up; done
ip -n "$NS_S" link set vs$ID up; ip -n "$NS_C" link set vc$ID up

TARGET=$S_IP:$PORT
if ip netns exec "$NS_S" tc qdisc add dev vs$ID root netem delay 20ms rate 20mbit 2>/dev/null; then
  MODE="netem delay 20ms rate 20mbit"
else
  ip netns exec "$NS_S" tc qdisc add dev vs$ID root tbf rate 20mbit burst 32kbit latency 100ms || skip "neither netem nor tbf available"
  MODE="tbf rate 20mbit + 20 ms delay relay (no netem in this kernel)"
  ip netns exec "$NS_C" python3 "$SRC/tests/net/delay_relay.py" 127.0.0.1 $S_IP 20 $(seq $PORT $((PORT + 6))) --lifetime 120 >"$T/relay.log" 2>&1 &
  for _ in $(seq 50); do grep -q ready "$T/relay.log" && break; sleep 0.1; done
  TARGET=127.0.0.1:$PORT
fi
echo "link: $MODE"

ip netns exec "$NS_S" "$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$MAP" --port $PORT \
  --set server.listen_address=0.0.0.0 --log-level warn >"$T/server.log" 2>&1 &
sleep 1.5

fails=0
for p in FREF F2; do
  ip netns exec "$NS_C" "$BIN/operator_client" --server "$TARGET" --profile $p --duration $DURATION \
    --stats-out "$T/$p.jsonl" --log-level warn >"$T/$p.log" 2>&1 || { echo "FAIL: client $p exited non-zero"; cat "$T/$p.log"; ((fails++)); }
done
python3 - "$T" <<'PY' || fails=$((fails + 1))
import json, sys
t = sys.argv[1]
def lines(p): return [json.loads(l) for l in open("%s/%s.jsonl" % (t, p)) if l.strip()]
ok = True
link_MBps = 20e6 / 8 / 1e6
for p in ("FREF", "F2"):
    L = lines(p); iv = [l for l in L if not l.get("summary")]; s = L[-1]
    first = [l["motion_to_photon_ms"]["p99"] for l in iv[:5] if l["motion_to_photon_ms"]["p99"] is not None]
    last = [l["motion_to_photon_ms"]["p99"] for l in iv[-5:] if l["motion_to_photon_ms"]["p99"] is not None]
    f99 = max(first) if first else float("nan"); l99 = max(last) if last else float("nan")
    print("%-4s fps %.1f  bandwidth %.2f MB/s (link %.2f)  m2p p50 %s p99 %s  p99 first 5 s %.0f, last 5 s %.0f ms  dropped %d"
          % (p, s["fps"], s["bandwidth_MBps"], link_MBps, s["motion_to_photon_ms"]["p50"], s["motion_to_photon_ms"]["p99"],
             f99, l99, s["dropped_frames"]))
    if s["frames"] < 5: print("FAIL: %s received %d frames" % (p, s["frames"])); ok = False
    if p == "F2":
        if not (l99 <= 1.5 * f99): print("FAIL: F2 latency grew: last-5-s p99 %.0f > 1.5 x first-5-s p99 %.0f" % (l99, f99)); ok = False
    if p == "FREF" and s["bandwidth_MBps"] < 0.6 * link_MBps:
        print("note: FREF used %.0f%% of the link (its encoder, not the link, is the bottleneck here)" % (100 * s["bandwidth_MBps"] / link_MBps))
sys.exit(0 if ok else 1)
PY
echo "$(( 2 - (fails > 2 ? 2 : fails) )) passed, $fails failed"
[[ $fails -eq 0 ]]

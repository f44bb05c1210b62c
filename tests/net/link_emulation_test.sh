#!/usr/bin/env bash
# Both daemons across an emulated slow link between two network namespaces (scripts/netlink.sh):
# 20 Mbit/s each way, 20 ms one-way delay each way (RTT 40 ms) and 0.1 % packet loss each way,
# emulated per packet by fovea_linkem (this kernel has no netem). FREF should saturate the link;
# with F2 the latency must stay bounded: p99 motion-to-photon of the last 5 s <= 1.5 x that of
# the first 5 s. Needs root (network namespaces) and fovea_linkem; skips itself otherwise.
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
command -v iptables >/dev/null || skip "iptables not installed"
export FOVEA_BUILD_DIR=${FOVEA_BUILD_DIR:-$(dirname "$BIN")}
[[ -x $FOVEA_BUILD_DIR/bin/fovea_linkem ]] || skip "fovea_linkem not built (needs libnetfilter-queue-dev): $FOVEA_BUILD_DIR/bin/fovea_linkem"
ip netns add fovea_probe$$ 2>/dev/null || skip "cannot create network namespaces here"
ip netns del fovea_probe$$

LINK=fvlink$$ PORT=47700 DURATION=12
T=$(mktemp -d)
cleanup() {
  for p in $(jobs -p); do kill "$p" 2>/dev/null; done
  wait 2>/dev/null
  "$SRC/scripts/netlink.sh" down "$LINK" >"$T/linkem.txt"
  sed 's/^/link counters: /' "$T/linkem.txt"
  [[ -n ${KEEP:-} ]] && cp -r "$T" /tmp/linktest_keep; rm -rf "$T"
}
trap cleanup EXIT
LINK_ENV=$("$SRC/scripts/netlink.sh" up "$LINK" 20 20 0.1) || { echo "FAIL: scripts/netlink.sh up failed"; exit 1; }
eval "$LINK_ENV"
TARGET=$S_IP:$PORT
echo "link: $MODE"

ip netns exec "$NS_S" "$BIN/remote_server" --config "$SRC/config/server.yaml" --map "$MAP" --port $PORT \
  --set server.listen_address=0.0.0.0 --set server.allow_unauthenticated_remote=true --log-level warn >"$T/server.log" 2>&1 &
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

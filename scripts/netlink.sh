#!/usr/bin/env bash
# An emulated network link between two network namespaces, for running the daemons under a given
# rate, one-way delay and packet loss on a kernel without `tc netem` (see docs/NETWORK.md).
#
#   scripts/netlink.sh up NAME RATE_MBIT DELAY_MS LOSS_PCT
#   scripts/netlink.sh down NAME
#   scripts/netlink.sh stats NAME
#   scripts/netlink.sh rate NAME RATE_MBIT
#
# `up` creates the namespaces ${NAME}_s (server) and ${NAME}_c (operator) joined by a veth pair,
# limits the rate with tbf on both egresses and adds DELAY_MS of delay and LOSS_PCT % of random
# loss to each direction (RTT = 2 x DELAY_MS) with one fovea_linkem per namespace; it prints
# shell-evaluable lines (NS_S= NS_C= S_IP= C_IP= MODE=) and exits 0 once the link is ready.
# RATE_MBIT 0 means no rate limit. `down` stops the emulators, prints their counters and deletes
# the namespaces; it is idempotent. `stats` prints the emulators' counters so far. `rate` re-shapes
# a link that is up to another rate (both ways, at once; 0: no limit), delay and loss unchanged.
# Needs root. Environment: FOVEA_BUILD_DIR (default $ROOT/build; fovea_linkem is in its bin/),
# FOVEA_NETLINK_SEED (loss PRNG seed, default 1).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
LINKEM=${FOVEA_BUILD_DIR:-$ROOT/build}/bin/fovea_linkem
DEV=fovea0  # the veth end's name inside each namespace

die() { echo "netlink.sh: $*" >&2; exit 2; }
usage() { die "usage: netlink.sh up NAME RATE_MBIT DELAY_MS LOSS_PCT | down NAME | stats NAME | rate NAME RATE_MBIT"; }
is_number() { [[ $1 =~ ^[0-9]+([.][0-9]+)?$ ]]; }

[[ $# -ge 2 ]] || usage
CMD=$1 NAME=$2
[[ $NAME =~ ^[A-Za-z0-9][A-Za-z0-9_-]{0,19}$ ]] || die "NAME must be 1-20 letters, digits, '_' or '-', got '$NAME'"
NS_S=${NAME}_s NS_C=${NAME}_c
RUN=/run/fovea-netlink/$NAME
[[ $(id -u) -eq 0 ]] || die "needs root (network namespaces, iptables, tc)"
for tool in ip tc iptables awk; do
  command -v "$tool" >/dev/null || die "'$tool' not found (scripts/setup.sh installs iproute2 and iptables)"
done

# Whether pid $1 is a running fovea_linkem (not another process that reused the pid, nor a zombie
# waiting for whoever adopted it to reap it).
linkem_running() {
  [[ $(cat "/proc/$1/comm" 2>/dev/null) == fovea_linkem ]] || return 1
  [[ $(awk '{ print $3 }' "/proc/$1/stat" 2>/dev/null) != Z ]]
}

signal_emulators() {
  local f pid
  for f in "$RUN"/*.pid; do
    [[ -f $f ]] || continue
    pid=$(<"$f")
    linkem_running "$pid" && kill "-$1" "$pid" 2>/dev/null
  done
  return 0
}

stop_emulators() {  # SIGTERM, then wait for each to print its counters and exit
  local f pid
  signal_emulators TERM
  for f in "$RUN"/*.pid; do
    [[ -f $f ]] || continue
    pid=$(<"$f")
    for _ in $(seq 50); do linkem_running "$pid" || break; sleep 0.05; done
    linkem_running "$pid" && kill -KILL "$pid" 2>/dev/null
    rm -f "$f"
  done
  return 0
}

print_counters() {  # the last counters line of each emulator, tagged with its namespace
  local ns
  for ns in "$NS_S" "$NS_C"; do
    [[ -f $RUN/$ns.err ]] && grep 'packets' "$RUN/$ns.err" | tail -1 | sed "s/^/$ns: /"
  done
  return 0
}

# tbf: a token bucket of ~1 ms of the rate (at least two MTU packets).
tbf_burst() { awk -v r="$1" 'BEGIN { b = r * 1e6 / 8 / 1000; if (b < 3028) b = 3028; printf "%d", b }'; }

down() {
  stop_emulators
  print_counters
  ip netns del "$NS_S" 2>/dev/null || true
  ip netns del "$NS_C" 2>/dev/null || true
  rm -rf "$RUN"
}

case $CMD in
  down)
    [[ $# -eq 2 ]] || usage
    down
    exit 0 ;;
  stats)
    [[ $# -eq 2 ]] || usage
    signal_emulators USR1
    sleep 0.2
    print_counters
    exit 0 ;;
  rate)
    [[ $# -eq 3 ]] || usage
    RATE=$3
    is_number "$RATE" || die "RATE_MBIT must be a number, got '$RATE'"
    [[ -d $RUN ]] || die "link '$NAME' is not up"
    for ns in "$NS_S" "$NS_C"; do
      if [[ $RATE == 0 || $RATE == 0.0 ]]; then
        tc -n "$ns" qdisc del dev "$DEV" root 2>/dev/null || true
      else
        tc -n "$ns" qdisc replace dev "$DEV" root tbf rate "${RATE}mbit" burst "$(tbf_burst "$RATE")" latency 100ms
      fi
    done
    exit 0 ;;
  up) [[ $# -eq 5 ]] || usage ;;
  *) usage ;;
esac

RATE=$3 DELAY=$4 LOSS=$5
is_number "$RATE" || die "RATE_MBIT must be a number, got '$RATE'"
is_number "$DELAY" || die "DELAY_MS must be a number, got '$DELAY'"
is_number "$LOSS" && awk -v l="$LOSS" 'BEGIN { exit !(l <= 100) }' || die "LOSS_PCT must be a number in [0, 100], got '$LOSS'"
[[ -x $LINKEM ]] || die "fovea_linkem not built: $LINKEM (needs libnetfilter-queue-dev; set FOVEA_BUILD_DIR)"
SEED=${FOVEA_NETLINK_SEED:-1}
[[ $SEED =~ ^[0-9]+$ ]] || die "FOVEA_NETLINK_SEED must be an unsigned integer, got '$SEED'"

# A subnet per link name, so that two links never look alike in logs.
A=$(( $(printf %s "$NAME" | cksum | cut -d' ' -f1) % 250 + 1 ))
S_IP=10.251.$A.1 C_IP=10.251.$A.2

down >/dev/null  # a link of the same name left over from an earlier run
mkdir -p "$RUN"
trap 'down >/dev/null' ERR
ip netns add "$NS_S" || die "cannot create network namespaces here"
ip netns add "$NS_C"
ip link add "$DEV" netns "$NS_S" type veth peer name "$DEV" netns "$NS_C" || { down >/dev/null; die "cannot create a veth pair here"; }
ip -n "$NS_S" addr add "$S_IP/24" dev "$DEV"
ip -n "$NS_C" addr add "$C_IP/24" dev "$DEV"

loss_p=$(awk -v l="$LOSS" 'BEGIN { printf "%.6f", l / 100 }')
# tbf: a queue of 100 ms.
burst=$(tbf_burst "$RATE")
# The emulator runs real-time (as netem runs in the kernel's timer context), so that busy daemons on
# the same cores do not add their scheduling delays to the link's.
RT=()
chrt -f 10 true 2>/dev/null && RT=(chrt -f 10)
i=0
for ns in "$NS_S" "$NS_C"; do
  ip -n "$ns" link set lo up
  # One MTU packet per skb: the loss must hit single packets, not 64 KB TSO/GSO super-packets.
  ip -n "$ns" link set dev "$DEV" gso_max_size 1500 gso_max_segs 1 mtu 1500
  # IPv4 only: the emulator sees what iptables sees, and IPv6 would pass beside it.
  ip netns exec "$ns" sysctl -qw net.ipv6.conf.all.disable_ipv6=1 2>/dev/null || true
  ip -n "$ns" link set dev "$DEV" up
  if [[ $RATE != 0 && $RATE != 0.0 ]]; then
    tc -n "$ns" qdisc add dev "$DEV" root tbf rate "${RATE}mbit" burst "$burst" latency 100ms
  fi
  ip netns exec "$ns" "${RT[@]}" "$LINKEM" --queue 0 --delay-ms "$DELAY" --loss "$loss_p" --seed $((SEED + i)) \
    </dev/null >"$RUN/$ns.out" 2>"$RUN/$ns.err" &
  echo $! >"$RUN/$ns.pid"
  i=$((i + 1))
done
for ns in "$NS_S" "$NS_C"; do
  for _ in $(seq 50); do grep -q '^ready' "$RUN/$ns.out" 2>/dev/null && break; sleep 0.1; done
  grep -q '^ready' "$RUN/$ns.out" || { cat "$RUN/$ns.err" >&2; down >/dev/null; die "fovea_linkem did not start in $ns"; }
  # Every packet arriving through the veth goes through the emulator, before conntrack and
  # routing. On arrival, not on departure: a packet held in OUTPUT still counts against its
  # sender's socket, and TCP's small-queue limit then stalls the sender (a few Mbit/s instead of
  # the rate); netem orphans its packets for this reason, an NFQUEUE cannot. Delaying A -> B at B's
  # ingress is the same link. No --queue-bypass: if an emulator dies its direction goes dead
  # instead of silently fast.
  ip netns exec "$ns" iptables -w -t raw -A PREROUTING -i "$DEV" -j NFQUEUE --queue-num 0 \
    || { down >/dev/null; die "iptables NFQUEUE rule failed in $ns (xt_NFQUEUE / nf_tables compat?)"; }
done
trap - ERR

MODE="veth, tbf ${RATE} Mbit/s each way, fovea_linkem ${DELAY} ms one-way delay and ${LOSS} % loss each way"
[[ $RATE == 0 || $RATE == 0.0 ]] && MODE="veth, no rate limit, fovea_linkem ${DELAY} ms one-way delay and ${LOSS} % loss each way"
echo "NS_S=$NS_S NS_C=$NS_C S_IP=$S_IP C_IP=$C_IP MODE=\"$MODE\""

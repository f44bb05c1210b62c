#!/usr/bin/env bash
# cmake --install into a temporary DESTDIR, for the prefix /usr/local and for a custom prefix: every
# tool, the configs where they belong (/etc/fovea, or <prefix>/etc/fovea), units whose ExecStart and
# config paths follow the prefix, sysusers.d and tmpfiles.d, the web view in <prefix>/share/fovea/web
# (served from there by the installed operator_client, one error naming it when it is missing;
# ports 24400-24403), nothing anywhere else. Then, with
# systemd's tools when present (else a SKIP line for that part): `systemd-analyze verify` on the
# installed units, their `systemd-analyze security` exposure no worse than 4.4 (the shipped units'
# before), and systemd-sysusers / systemd-tmpfiles applied to the tree create the fovea user and
# /var/lib/fovea.
#   install_test.sh BUILD_DIR
set -u
BUILD=$1
source "$(dirname "$0")/lib.sh"
MAX_EXPOSURE=4.4

check_tree() {  # DESTDIR PREFIX CONFDIR PORT
  local D=$1 prefix=$2 conf=$3 name=$2
  for f in remote_server operator_client fovea_handoff_reader; do
    [[ -x $D$prefix/bin/$f ]] && ok "$name: bin/$f" || bad "$name: bin/$f not installed"
  done
  "$D$prefix/bin/remote_server" --version | grep -q "^remote_server [0-9]" && ok "$name: installed remote_server --version" \
    || bad "$name: installed remote_server --version"
  for f in server.yaml client.yaml profiles/F2.yaml profiles/FREF.yaml gaze/sweep.csv; do
    [[ -f $D$conf/$f ]] && ok "$name: $conf/$f" || bad "$name: $conf/$f missing"
  done
  grep -q "^  listen_address: 127.0.0.1" "$D$conf/server.yaml" && ok "$name: installed server.yaml listens on loopback" \
    || bad "$name: installed server.yaml does not listen on loopback only"
  local u=$D$prefix/lib/systemd/system
  grep -qx "ExecStart=$prefix/bin/remote_server --config $conf/server.yaml" "$u/fovea-remote.service" \
    && ok "$name: fovea-remote ExecStart" || bad "$name: fovea-remote ExecStart: $(grep ExecStart "$u/fovea-remote.service")"
  grep -qx "ExecStart=$prefix/bin/operator_client --config $conf/client.yaml" "$u/fovea-operator.service" \
    && ok "$name: fovea-operator ExecStart" || bad "$name: fovea-operator ExecStart: $(grep ExecStart "$u/fovea-operator.service")"
  for unit in fovea-remote fovea-operator; do
    for line in "ReadOnlyPaths=$conf" "RestartPreventExitStatus=2" "StartLimitBurst=5" "StartLimitIntervalSec=60" "User=fovea"; do
      grep -qx "$line" "$u/$unit.service" || bad "$name: $unit.service lacks $line"
    done
    grep -q "@[A-Z_]*@" "$u/$unit.service" && bad "$name: $unit.service has an unreplaced @VAR@"
  done
  grep -q "^u fovea " "$D$prefix/lib/sysusers.d/fovea.conf" && ok "$name: sysusers.d/fovea.conf" || bad "$name: no sysusers.d/fovea.conf"
  grep -q "^d /var/lib/fovea " "$D$prefix/lib/tmpfiles.d/fovea.conf" && ok "$name: tmpfiles.d/fovea.conf" || bad "$name: no tmpfiles.d/fovea.conf"
  web_view_served "$name" "$D$prefix/bin" "$D$prefix/share/fovea/web" "$4" "$BUILD"
  local stray
  stray=$(cd "$D" && find . \( -type f -o -type l \) | sed 's|^\.||' | grep -v "^$prefix/" | grep -v "^$conf/")
  [[ -z $stray ]] && ok "$name: nothing outside $prefix and $conf" || bad "$name: installed outside the prefix: $stray"
  systemd_checks "$D" "$prefix" "$name"
}

systemd_checks() {  # DESTDIR PREFIX NAME
  local D=$1 prefix=$2 name=$3 u=$1$2/lib/systemd/system
  if ! command -v systemd-analyze >/dev/null; then
    echo "SKIP $name: systemd-analyze not installed (Debian: systemd): units not verified"; return
  fi
  # verify resolves ExecStart= and the other paths inside the installed tree (--root). The root gets
  # what a system has around it: systemd's own units and /bin/kill (ExecReload), and the units copied
  # to /etc/systemd/system, as `systemctl link` would for a prefix outside systemd's search path.
  mkdir -p "$D/usr/lib/systemd" "$D/bin" "$D/etc/systemd/system"
  cp -r /usr/lib/systemd/system "$D/usr/lib/systemd/" && cp /bin/kill "$D/bin/kill"
  cp "$u/fovea-remote.service" "$u/fovea-operator.service" "$D/etc/systemd/system/"
  if systemd-analyze verify --root="$D" fovea-remote.service fovea-operator.service >"$T/verify" 2>&1 \
     && ! grep -q . "$T/verify"; then
    ok "$name: systemd-analyze verify clean"
  else
    bad "$name: systemd-analyze verify: $(cat "$T/verify")"
  fi
  for unit in fovea-remote fovea-operator; do
    (cd "$D/etc/systemd/system" && systemd-analyze security --offline=true --root="$D" "$unit.service") >"$T/sec" 2>&1
    local score
    score=$(sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p' "$T/sec")
    if [[ -n $score ]] && python3 -c "import sys; sys.exit(0 if $score <= $MAX_EXPOSURE else 1)"; then
      ok "$name: $unit security exposure $score (<= $MAX_EXPOSURE)"
    else
      bad "$name: $unit security exposure '${score:-?}' above $MAX_EXPOSURE: $(tail -3 "$T/sec")"
    fi
  done
  if [[ $(id -u) -eq 0 ]] && command -v systemd-sysusers >/dev/null && command -v systemd-tmpfiles >/dev/null; then
    mkdir -p "$D/etc"
    systemd-sysusers --root="$D" "$D$prefix/lib/sysusers.d/fovea.conf" >"$T/su" 2>&1 || bad "$name: systemd-sysusers: $(cat "$T/su")"
    grep -q "^fovea:x:[0-9]*:[0-9]*:.*:/var/lib/fovea:/usr/sbin/nologin$" "$D/etc/passwd" 2>/dev/null \
      && ok "$name: systemd-sysusers creates the fovea user" || bad "$name: no fovea user after systemd-sysusers: $(cat "$D/etc/passwd" 2>&1)"
    systemd-tmpfiles --root="$D" --create "$D$prefix/lib/tmpfiles.d/fovea.conf" >"$T/tf" 2>&1 || bad "$name: systemd-tmpfiles: $(cat "$T/tf")"
    local uid
    uid=$(awk -F: '$1 == "fovea" { print $3 }' "$D/etc/passwd" 2>/dev/null)
    [[ -n $uid && $(stat -c %u:%a "$D/var/lib/fovea" 2>/dev/null) == "$uid:750" ]] && ok "$name: systemd-tmpfiles creates /var/lib/fovea" \
      || bad "$name: /var/lib/fovea after systemd-tmpfiles: $(stat -c %u:%a "$D/var/lib/fovea" 2>&1), fovea uid '$uid'"
  else
    echo "SKIP $name: not root or no systemd-sysusers/systemd-tmpfiles: sysusers.d/tmpfiles.d not applied"
  fi
}

for c in "/usr/local /etc/fovea 24400" "/opt/fovea-test /opt/fovea-test/etc/fovea 24402"; do
  read -r prefix conf port <<<"$c"
  D=$T/root$(echo "$prefix" | tr / _)
  if DESTDIR=$D cmake --install "$BUILD" --prefix "$prefix" >"$T/install.log" 2>&1; then
    check_tree "$D" "$prefix" "$conf" "$port"
  else
    bad "cmake --install --prefix $prefix: $(tail -5 "$T/install.log")"
  fi
done
# FOVEA_CONFIG_INSTALL_DIR (a cache option): the install script run as cmake --install runs it.
SRC=$(sed -n 's/^CMAKE_HOME_DIRECTORY:INTERNAL=//p' "$BUILD/CMakeCache.txt")
if DESTDIR=$T/override cmake -DCMAKE_INSTALL_PREFIX=/srv/fovea -DFOVEA_SOURCE_DIR="$SRC" -DFOVEA_BINARY_DIR="$T/override-build" \
     -DFOVEA_CONFIG_INSTALL_DIR=/etc/fovea-site -DFOVEA_BINDIR_REL=bin -DFOVEA_DOCDIR_REL=share/doc/fovea \
     -P "$SRC/cmake/FoveaInstall.cmake" >"$T/override.log" 2>&1 \
   && [[ -f $T/override/etc/fovea-site/server.yaml ]] \
   && grep -qx "ExecStart=/srv/fovea/bin/remote_server --config /etc/fovea-site/server.yaml" "$T/override/srv/fovea/lib/systemd/system/fovea-remote.service"; then
  ok "FOVEA_CONFIG_INSTALL_DIR=/etc/fovea-site: configs and units follow it"
else
  bad "FOVEA_CONFIG_INSTALL_DIR: $(tail -3 "$T/override.log")"
fi
summary

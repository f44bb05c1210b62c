#!/usr/bin/env bash
# The Debian package: cpack -G DEB from the build tree, then what dpkg-deb says of it — the three
# tools, the units, sysusers.d and tmpfiles.d under /usr, the configs under /etc/fovea and marked as
# conffiles, a postinst that creates the user, shared-library dependencies, the web view in
# /usr/share/fovea/web — and the units it ships verified by systemd-analyze inside the unpacked tree
# (when systemd-analyze exists), the web view served by the unpacked operator_client (ports 24404-24405).
#   package_test.sh BUILD_DIR
set -u
BUILD=$1
source "$(dirname "$0")/lib.sh"
for tool in cpack dpkg-deb dpkg-shlibdeps; do
  command -v $tool >/dev/null || { echo "SKIP: $tool not installed (Debian: cmake, dpkg-dev)"; exit 0; }
done
if ! cpack -G DEB -B "$T/deb" --config "$BUILD/CPackConfig.cmake" >"$T/cpack.log" 2>&1; then
  echo "FAIL cpack: $(tail -5 "$T/cpack.log")"; exit 1
fi
DEB=$(ls "$T"/deb/fovea_*.deb 2>/dev/null | head -1)
[[ -f $DEB ]] || { echo "FAIL: no fovea_*.deb in $T/deb: $(ls "$T/deb")"; exit 1; }
ok "cpack: $(basename "$DEB"), $(du -h "$DEB" | cut -f1)"
dpkg-deb --info "$DEB" >"$T/info"
dpkg-deb --contents "$DEB" | awk '{ print $NF }' >"$T/contents"
grep -q "^ Package: fovea$" "$T/info" && ok "control: Package fovea" || bad "control: no Package: fovea"
grep -q "^ Depends: .*libc6" "$T/info" && ok "control: shared-library Depends" || bad "control: no Depends from dpkg-shlibdeps"
for f in ./usr/bin/remote_server ./usr/bin/operator_client ./usr/bin/fovea_handoff_reader \
         ./usr/lib/systemd/system/fovea-remote.service ./usr/lib/systemd/system/fovea-operator.service \
         ./usr/lib/sysusers.d/fovea.conf ./usr/lib/tmpfiles.d/fovea.conf \
         ./etc/fovea/server.yaml ./etc/fovea/client.yaml ./etc/fovea/profiles/F2.yaml ./usr/share/doc/fovea/README.md \
         ./usr/share/fovea/web/index.html ./usr/share/fovea/web/app.js; do
  grep -qx -- "$f" "$T/contents" && ok "contents: $f" || bad "contents: $f missing"
done
mkdir "$T/ctrl" && dpkg-deb --control "$DEB" "$T/ctrl"
conf_in_pkg=$(grep -c '^\./etc/fovea/.*[^/]$' "$T/contents")
conffiles=$(grep -c '^/etc/fovea/' "$T/ctrl/conffiles" 2>/dev/null)
[[ $conf_in_pkg -gt 0 && $conf_in_pkg == "$conffiles" ]] && ok "conffiles: all $conffiles files under /etc/fovea" \
  || bad "conffiles: $conffiles listed, $conf_in_pkg files under /etc/fovea"
grep -q "systemd-sysusers /usr/lib/sysusers.d/fovea.conf" "$T/ctrl/postinst" && [[ -x $T/ctrl/postinst ]] \
  && ok "postinst creates the fovea user" || bad "postinst does not run systemd-sysusers"
sh -n "$T/ctrl/postinst" || bad "postinst: shell syntax"
mkdir "$T/root" && dpkg-deb -x "$DEB" "$T/root"
grep -qx "ExecStart=/usr/bin/remote_server --config /etc/fovea/server.yaml" "$T/root/usr/lib/systemd/system/fovea-remote.service" \
  && ok "unit: ExecStart /usr/bin, config /etc/fovea" || bad "unit: $(grep ExecStart "$T/root/usr/lib/systemd/system/fovea-remote.service")"
if command -v systemd-analyze >/dev/null; then
  mkdir -p "$T/root/bin" && cp -rn /usr/lib/systemd/system/. "$T/root/usr/lib/systemd/system/" && cp /bin/kill "$T/root/bin/"
  if systemd-analyze verify --root="$T/root" fovea-remote.service fovea-operator.service >"$T/verify" 2>&1 && ! grep -q . "$T/verify"; then
    ok "systemd-analyze verify of the packaged units clean"
  else
    bad "systemd-analyze verify: $(cat "$T/verify")"
  fi
else
  echo "SKIP: systemd-analyze not installed (Debian: systemd): packaged units not verified"
fi
"$T/root/usr/bin/operator_client" --version | grep -q "^operator_client [0-9]" && ok "packaged operator_client --version runs" \
  || bad "packaged operator_client --version"
web_view_served "packaged" "$T/root/usr/bin" "$T/root/usr/share/fovea/web" 24404 "$BUILD"
summary

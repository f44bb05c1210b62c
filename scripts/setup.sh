#!/usr/bin/env bash
# Installs every dependency from Debian 12's packages (as root) and builds Fovea (Release) into
# build/. Idempotent: once the packages are there, a second run only rebuilds what changed.
#   scripts/setup.sh            install (if needed) + configure + build
#   FOVEA_SKIP_INSTALL=1 ...    build only
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${FOVEA_BUILD_DIR:-$ROOT/build}
JOBS=${FOVEA_JOBS:-2}

PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config git
  libeigen3-dev libpcl-dev libopencv-dev libembree-dev
  libboost-dev libboost-program-options-dev libyaml-cpp-dev libspdlog-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev libzstd-dev zlib1g-dev libdraco-dev libssl-dev
  clang libclang-rt-14-dev
  python3 python3-numpy python3-matplotlib libopenni2-dev
  libglfw3-dev libgl-dev libegl-dev libegl-mesa0 libgl1-mesa-dri libpng-dev
  xvfb xauth imagemagick
  nodejs chromium
  libnetfilter-queue-dev iptables
  systemd dpkg-dev
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [[ ${FOVEA_SKIP_INSTALL:-0} != 1 && ${#missing[@]} -gt 0 ]]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""
  [[ $(id -u) -ne 0 ]] && SUDO=sudo
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -q
  $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
fi

# npm packages from their lock files: three.js for the web view (operator_client/web), and the
# test tools (tests/web: @foxglove/ws-protocol's FoxgloveClient, puppeteer-core for chromium).
for dir in "$ROOT/operator_client/web" "$ROOT/tests/web"; do
  if [[ ! -f $dir/node_modules/.package-lock.json || $dir/package-lock.json -nt $dir/node_modules/.package-lock.json ]]; then
    if command -v npm > /dev/null; then
      echo "setup: npm ci in $dir"
      (cd "$dir" && npm ci --no-audit --no-fund)
    else
      echo "setup: npm is missing; $dir/node_modules not installed (the web view and its tests need it)"
    fi
  fi
done

export CCACHE_DIR=${CCACHE_DIR:-$HOME/.cache/ccache}
export CCACHE_BASEDIR=$ROOT  # relative paths in the cache key: clones elsewhere reuse it
if [[ ! -f $BUILD/build.ninja ]]; then
  cmake -S "$ROOT" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release
fi
cmake --build "$BUILD" -j "$JOBS"
echo "setup: built into $BUILD/bin"

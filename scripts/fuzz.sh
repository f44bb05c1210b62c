#!/usr/bin/env bash
# Builds the libFuzzer target for the `fovea` decoder with clang, AddressSanitizer and UBSan in its
# own build directory, seeds a corpus with real payloads and fuzzes for a fixed time.
#   scripts/fuzz.sh [SECONDS]          default 300; exit status non-zero if a crash was found
#   FOVEA_FUZZ_BUILD_DIR=...           default build-fuzz
# Crashes land in $BUILD/crashes/ (reproduce: $BUILD/fovea_decode_fuzz FILE).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${FOVEA_FUZZ_BUILD_DIR:-$ROOT/build-fuzz}
SECONDS_TO_RUN=${1:-300}
export CCACHE_DIR=${CCACHE_DIR:-$HOME/.cache/ccache}
export CCACHE_BASEDIR=$ROOT
if ! command -v clang++ >/dev/null; then
  echo "fuzz: clang++ not found (scripts/setup.sh installs clang and libclang-rt-14-dev)" >&2
  exit 2
fi
if [[ ! -f $BUILD/build.ninja ]]; then
  cmake -S "$ROOT/tests/fuzz" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
    -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache
fi
cmake --build "$BUILD" -j "${FOVEA_JOBS:-1}"
mkdir -p "$BUILD/corpus" "$BUILD/crashes"
"$BUILD/fovea_fuzz_seeds" "$BUILD/corpus"
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
echo "fuzz: fovea decoder for ${SECONDS_TO_RUN}s"
"$BUILD/fovea_decode_fuzz" -max_total_time="$SECONDS_TO_RUN" -max_len=65536 -timeout=10 -rss_limit_mb=2048 \
  -artifact_prefix="$BUILD/crashes/" -print_final_stats=1 "$BUILD/corpus"

#!/usr/bin/env bash
# Builds if needed (scripts/setup.sh) and runs the whole test suite. Exit status = result.
# FOVEA_REQUIRE_DATA=1 turns a test that would skip for missing ../shared/data into a failure.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${FOVEA_BUILD_DIR:-$ROOT/build}
"$ROOT/scripts/setup.sh"
cd "$BUILD"
ctest --output-on-failure -j "${FOVEA_JOBS:-2}" --timeout 600

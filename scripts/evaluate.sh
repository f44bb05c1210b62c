#!/usr/bin/env bash
# Reproduces the paper's evaluation with the real daemons (see scripts/evaluate.py).
#   scripts/evaluate.sh [--quick] [--datasets office1,five_people,...] [--positions N] [--seconds S]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
[[ -x ${FOVEA_BUILD_DIR:-$ROOT/build}/bin/remote_server ]] || "$ROOT/scripts/setup.sh"
exec /usr/bin/python3 "$ROOT/scripts/evaluate.py" "$@"

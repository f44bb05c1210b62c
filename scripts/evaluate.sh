#!/usr/bin/env bash
# Reproduces the paper's evaluation with the real daemons (see scripts/evaluate.py, docs/RESULTS.md).
#   scripts/evaluate.sh [--quick] [--datasets LIV,OFF,BAL,redkitchen,office1,...] [--positions N]
#                       [--frames N] [--seconds S] [--conditions loopback,100mbit_10ms,20mbit_20ms_0.1loss] [--out DIR]
#   scripts/evaluate.sh --live-only [--datasets LIV,OFF,BAL,redkitchen]: only the live pass (Table V and the
#                       live map's figures), written into that section of docs/RESULTS.md in place.
# The emulated links need root (network namespaces); without it only loopback runs, with a note.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
[[ -x ${FOVEA_BUILD_DIR:-$ROOT/build}/bin/remote_server ]] || "$ROOT/scripts/setup.sh"
exec /usr/bin/python3 "$ROOT/scripts/evaluate.py" "$@"

#!/usr/bin/env bash
# setup.sh, then configures and builds a Release tree in build/ (binaries in
# build/bin). Extra arguments go to the cmake configure step, e.g.
#   scripts/build.sh -DVO_BUILD_SERVICE=OFF
set -euo pipefail

log() { echo "[$(date '+%Y-%m-%d %H:%M:%S')] build: $*"; }

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"

log "setup"
scripts/setup.sh
log "configure (build/, Release)"
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release "$@"
log "compile with $(nproc) jobs"
cmake --build build -j"$(nproc)"
log "done: binaries in build/bin"

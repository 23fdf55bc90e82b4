#!/usr/bin/env bash
# build.sh, then runs the engine on the bundled KITTI excerpt
# (tests/data/kitti00_sample, frames 0-29 of sequence 00), prints the score
# against its ground truth, and writes the trajectory and its plot to out/demo/.
# No arguments, no network, no data outside the repository. The last lines
# printed are the paths of the files written.
set -euo pipefail

log() { echo "[$(date '+%Y-%m-%d %H:%M:%S')] demo: $*"; }

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"

log "build"
scripts/build.sh

OUT="out/demo"
mkdir -p "${OUT}"
log "run on tests/data/kitti00_sample (30 frames, ~26 m)"
# The clip is shorter than the devkit's 100-800 m segments: score 5-20 m ones.
build/bin/vo_client run --sequence=tests/data/kitti00_sample --lengths=5,10,15,20 \
  --output="${OUT}/poses.txt" --plot="${OUT}/trajectory.png"
log "done; wrote:"
echo "${ROOT}/${OUT}/poses.txt"
echo "${ROOT}/${OUT}/trajectory.png"

#!/usr/bin/env bash
# Server CPU per frame with 0, 1 and 10 Foxglove clients subscribed to every
# channel (docs/BENCHMARKS.md, "Foxglove viewers"). Streams the sequence RUNS
# times per client count to one vo_server on 127.0.0.1 and reads the server's
# CPU time (utime + stime, all threads, and the vo-foxglove thread alone)
# from /proc before and after.
#
#   scripts/bench-foxglove.sh [BUILD_DIR] [SEQUENCE] [RUNS]
# Needs the Node packages of tests/foxglove (npm ci there, or run its CTest once).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${1:-${ROOT}/build}"
SEQUENCE="${2:-${ROOT}/tests/data/kitti00_sample}"
RUNS="${3:-5}"
NODE_MODULES="${BUILD}/foxglove_npm/node_modules"
WORK="$(mktemp -d)"
trap 'rm -rf "${WORK}"' EXIT
TICKS="$(getconf CLK_TCK)"
frames_per_run="$(ls "${SEQUENCE}/image_0" | wc -l)"

cpu_ticks() {  # PID [THREAD_NAME]: utime + stime of the process or of one named thread
  local stat="/proc/$1/stat"
  if [[ $# -gt 1 ]]; then
    stat="$(grep -lx "$2" /proc/"$1"/task/*/comm | head -1 | sed 's/comm$/stat/')"
  fi
  awk '{ sub(/.*\) /, ""); print $12 + $13 }' "${stat}"
}

echo "clients frames server_ms_per_frame foxglove_thread_ms_per_frame messages"
for clients in 0 1 10; do
  "${BUILD}/bin/vo_server" --listen=127.0.0.1:0 --port_file="${WORK}/port" --workers=2 \
    --foxglove_listen=127.0.0.1:0 --foxglove_port_file="${WORK}/fox" \
    --foxglove_max_clients=16 2>"${WORK}/server.log" &
  server=$!
  while [[ ! -s "${WORK}/port" ]]; do sleep 0.1; done
  viewers=""
  if [[ ${clients} -gt 0 ]]; then
    NODE_PATH="${NODE_MODULES}" node "${ROOT}/tests/foxglove/viewers.js" "$(cat "${WORK}/fox")" \
      "${clients}" >"${WORK}/viewers.out" &
    viewers=$!
    sleep 1
  fi
  before="$(cpu_ticks "${server}")"
  before_fox="$(cpu_ticks "${server}" vo-foxglove)"
  for ((run = 0; run < RUNS; ++run)); do
    "${BUILD}/bin/vo_client" stream --server="127.0.0.1:$(cat "${WORK}/port")" \
      --sequence="${SEQUENCE}" >/dev/null 2>&1
  done
  sleep 1  # the last path messages and unadvertisements
  after="$(cpu_ticks "${server}")"
  after_fox="$(cpu_ticks "${server}" vo-foxglove)"
  messages=0
  if [[ -n "${viewers}" ]]; then
    kill -TERM "${viewers}"
    wait "${viewers}" || true
    messages="$(sed -n 's/.*"messages":\([0-9]*\).*/\1/p' "${WORK}/viewers.out")"
  fi
  kill -TERM "${server}"
  wait "${server}" || true
  rm -f "${WORK}/port" "${WORK}/fox"
  frames=$((frames_per_run * RUNS))
  awk -v c="${clients}" -v f="${frames}" -v t="$((after - before))" \
    -v x="$((after_fox - before_fox))" -v hz="${TICKS}" -v m="${messages}" \
    'BEGIN { printf "%d %d %.2f %.3f %d\n", c, f, 1000 * t / hz / f, 1000 * x / hz / f, m }'
done

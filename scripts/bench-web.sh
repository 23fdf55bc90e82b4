#!/usr/bin/env bash
# Server CPU per frame with 0, 1 and 10 live web viewers of the session:
# utime + stime of vo_server (/proc/PID/stat) over one `vo_client stream
# --preload` run, with N `curl -N` readers of /api/sessions/<id>/events.
#   scripts/bench-web.sh [SEQUENCE_DIR] [ROUNDS]
# Needs build/bin/vo_server and vo_client (Release) and curl.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${ROOT}/build/bin"
SEQ="${1:-}"
if [[ -z "${SEQ}" ]]; then
  SEQ="${ROOT}/tests/data/kitti00_sample"
  [[ -d "${ROOT}/../shared/data/kitti_seq00_0000-0099" ]] &&
    SEQ="${ROOT}/../shared/data/kitti_seq00_0000-0099"
fi
ROUNDS="${2:-3}"
WORK="$(mktemp -d)"
trap 'kill "${SERVER_PID}" 2>/dev/null || true; rm -rf "${WORK}"' EXIT

"${BIN}/vo_server" --listen=127.0.0.1:0 --port_file="${WORK}/port" \
  --http_listen=127.0.0.1:0 --http_port_file="${WORK}/http" --max_viewers=16 \
  >"${WORK}/server.log" 2>&1 &
SERVER_PID=$!
for _ in $(seq 100); do [[ -s "${WORK}/port" ]] && break; sleep 0.1; done
GRPC="127.0.0.1:$(cat "${WORK}/port")"
HTTP="http://127.0.0.1:$(cat "${WORK}/http")"
TICKS="$(getconf CLK_TCK)"

cpu_ticks() { awk '{print $14 + $15}' "/proc/${SERVER_PID}/stat"; }
newest_session() {
  curl -s "${HTTP}/api/sessions" | /usr/bin/python3 -c \
    'import json,sys; s=json.load(sys.stdin)["sessions"]; print(s[-1]["sessionId"] if s else "")'
}

echo "sequence ${SEQ}, ${ROUNDS} rounds, $(nproc) cores, $(date -u '+%Y-%m-%d %H:%M UTC')"
echo "viewers  frames  server_cpu_ms_per_frame  fps"
for viewers in 0 1 10; do
  for round in $(seq "${ROUNDS}"); do
    before="$(newest_session)"
    start="$(cpu_ticks)"
    "${BIN}/vo_client" stream --server="${GRPC}" --sequence="${SEQ}" --preload --json \
      >"${WORK}/run.json" 2>/dev/null &
    client=$!
    id=""
    while [[ -z "${id}" || "${id}" == "${before}" ]]; do id="$(newest_session)"; done
    pids=()
    for _ in $(seq "${viewers}"); do
      curl -sN "${HTTP}/api/sessions/${id}/events?from_frame=0" >/dev/null &
      pids+=($!)
    done
    wait "${client}"
    end="$(cpu_ticks)"
    for p in "${pids[@]}"; do kill "${p}" 2>/dev/null || true; done
    frames="$(/usr/bin/python3 -c 'import json,sys; d=json.loads(open(sys.argv[1]).read().strip().splitlines()[-1]); print(d["frames"], d["fps"])' "${WORK}/run.json")"
    read -r n fps <<<"${frames}"
    awk -v v="${viewers}" -v n="${n}" -v t=$((end - start)) -v hz="${TICKS}" -v fps="${fps}" \
      'BEGIN { printf "%7d  %6d  %23.1f  %5.1f\n", v, n, t * 1000 / hz / n, fps }'
  done
done

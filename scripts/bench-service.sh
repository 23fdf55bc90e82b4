#!/usr/bin/env bash
# Service benchmarks for docs/BENCHMARKS.md: stream vs in-process run, added
# latency of raw frames, session scaling and server RSS per idle session.
# Everything on 127.0.0.1 with ephemeral ports. Run it on an idle machine:
# the figures are wall-clock times.
#
#   scripts/bench-service.sh [SEQUENCE_DIR] [REPEATS]
#
# SEQUENCE_DIR defaults to ../shared/data/kitti_seq00_0000-0099 when present,
# else the bundled tests/data/kitti00_sample. Each figure is the median of
# REPEATS runs (default 3). Needs build/bin (scripts/build.sh).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"
BIN="${ROOT}/build/bin"
SEQ="${1:-}"
if [[ -z "${SEQ}" ]]; then
  if [[ -d "${ROOT}/../shared/data/kitti_seq00_0000-0099" ]]; then
    SEQ="${ROOT}/../shared/data/kitti_seq00_0000-0099"
  else
    SEQ="${ROOT}/tests/data/kitti00_sample"
  fi
fi
REPEATS="${2:-3}"
for b in vo_server vo_client; do
  [[ -x "${BIN}/${b}" ]] || { echo "bench-service: ${BIN}/${b} missing; run scripts/build.sh" >&2; exit 2; }
done

TMP="$(mktemp -d /tmp/vo-bench-service.XXXXXX)"
SERVER_PID=""
cleanup() {
  [[ -n "${SERVER_PID}" ]] && kill "${SERVER_PID}" 2>/dev/null && wait "${SERVER_PID}" 2>/dev/null
  rm -rf "${TMP}"
}
trap cleanup EXIT

log() { echo "[$(date '+%H:%M:%S')] bench-service: $*" >&2; }
# JSON number field of the last line of a file.
field() { tail -n 1 "$1" | grep -o "\"$2\": *[-0-9.e+]*" | sed -n 1p | sed 's/.*: *//'; }
median() { sort -g | awk '{a[NR]=$1} END {if (NR%2) print a[(NR+1)/2]; else print (a[NR/2]+a[NR/2+1])/2}'; }
rss_kb() { awk '/^VmRSS/ {print $2}' "/proc/$1/status"; }

start_server() {
  rm -f "${TMP}/port"
  "${BIN}/vo_server" --listen=127.0.0.1:0 --port_file="${TMP}/port" "$@" \
    >"${TMP}/server.log" 2>&1 &
  SERVER_PID=$!
  for _ in $(seq 1 200); do
    [[ -s "${TMP}/port" ]] && break
    kill -0 "${SERVER_PID}" 2>/dev/null || { cat "${TMP}/server.log" >&2; exit 1; }
    sleep 0.05
  done
  ADDR="127.0.0.1:$(cat "${TMP}/port")"
}
stop_server() {
  kill "${SERVER_PID}" 2>/dev/null || true
  wait "${SERVER_PID}" 2>/dev/null || true
  SERVER_PID=""
}

FRAMES="$(ls "${SEQ}/image_0" | wc -l)"
echo "# stereo-vo service benchmarks, $(date -u '+%Y-%m-%d %H:%M UTC'), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "# sequence ${SEQ} (${FRAMES} frames), median of ${REPEATS} runs"

# --- 1. run vs stream throughput (PNG, window 4) ------------------------------
log "run vs stream (png)"
start_server
for r in $(seq 1 "${REPEATS}"); do
  "${BIN}/vo_client" run --sequence="${SEQ}" --json >"${TMP}/run.${r}" 2>/dev/null
  "${BIN}/vo_client" stream --server="${ADDR}" --sequence="${SEQ}" --json >"${TMP}/png.${r}" 2>/dev/null
  # Raw frames preloaded: the client's PNG decoding would otherwise share the
  # two cores with the engine and slow it down, which is not what streaming
  # adds (a robot has its pixels already).
  "${BIN}/vo_client" stream --server="${ADDR}" --sequence="${SEQ}" --encoding=raw --window=1 \
    --preload --json >"${TMP}/raw.${r}" 2>/dev/null
done
run_fps="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/run.${r}" fps; done | median)"
run_ms="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/run.${r}" median_ms_per_frame; done | median)"
png_fps="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/png.${r}" fps; done | median)"
raw_p50="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/raw.${r}" latency_p50_ms; done | median)"
raw_p99="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/raw.${r}" latency_p99_ms; done | median)"
raw_ms="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/raw.${r}" median_ms_per_frame; done | median)"
add_p50="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/raw.${r}" added_latency_p50_ms; done | median)"
add_p99="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/raw.${r}" added_latency_p99_ms; done | median)"
png_mb="$(field "${TMP}/png.1" bytes_sent)"
raw_mb="$(field "${TMP}/raw.1" bytes_sent)"
stop_server
awk -v a="${run_fps}" -v b="${png_fps}" 'BEGIN {printf "run_fps %.1f  stream_png_fps %.1f  ratio %.2f\n", a, b, b / a}'
awk -v m="${run_ms}" -v p="${raw_p50}" -v q="${raw_p99}" -v e="${raw_ms}" \
  'BEGIN {printf "run engine ms/frame %.2f  stream raw window=1 preloaded: latency p50 %.2f p99 %.2f, engine in the server %.2f ms/frame\n", m, p, q, e}'
awk -v a="${add_p50}" -v b="${add_p99}" -v p="${raw_p50}" -v m="${run_ms}" \
  'BEGIN {printf "added latency per frame (latency - that frame'"'"'s Track() time): p50 %.2f p99 %.2f ms; latency p50 - run engine median: %.2f ms\n", a, b, p - m}'
echo "bytes sent: png ${png_mb}  raw ${raw_mb}"

# --- 1b. cost of --checkpoint_dir (raw frames, window 1) -----------------------
log "checkpoint overhead"
start_server --checkpoint_dir="${TMP}/checkpoints"
for r in $(seq 1 "${REPEATS}"); do
  "${BIN}/vo_client" stream --server="${ADDR}" --sequence="${SEQ}" --encoding=raw --window=1 \
    --preload --json >"${TMP}/ckpt.${r}" 2>/dev/null
done
stop_server
ckpt_p50="$(for r in $(seq 1 "${REPEATS}"); do field "${TMP}/ckpt.${r}" latency_p50_ms; done | median)"
awk -v a="${raw_p50}" -v b="${ckpt_p50}" \
  'BEGIN {printf "latency p50 raw window=1: %.2f ms without checkpoints, %.2f ms with --checkpoint_dir (+%.2f)\n", a, b, b - a}'

# --- 2. session scaling, --engine_threads=1 ----------------------------------
# Clients preload their frames (decoded before the clock starts): on this
# machine they share the two cores with the server, and the figure is the
# server's. Each session has its own copy of the clip in client memory.
for n in 1 2 4; do
  log "${n} concurrent sessions"
  start_server --engine_threads=1
  agg=()
  for r in $(seq 1 "${REPEATS}"); do
    pids=()
    # All clients load their frames first and start sending together.
    start="$(awk -v t="$(date +%s.%N)" -v n="${n}" 'BEGIN {printf "%.3f", t + 3 + n}')"
    for s in $(seq 1 "${n}"); do
      "${BIN}/vo_client" stream --server="${ADDR}" --sequence="${SEQ}" --encoding=raw --preload \
        --start_at_unix_s="${start}" --json >"${TMP}/scale.${n}.${s}" 2>/dev/null &
      pids+=($!)
    done
    for p in "${pids[@]}"; do wait "${p}"; done
    # Frames of all sessions / (last answer of any - first send of any).
    agg+=("$(for s in $(seq 1 "${n}"); do
      echo "$(field "${TMP}/scale.${n}.${s}" first_send_unix_s) $(field "${TMP}/scale.${n}.${s}" last_answer_unix_s)"
    done | awk -v n="${n}" -v f="${FRAMES}" \
      'NR == 1 {a = $1; b = $2} {if ($1 < a) a = $1; if ($2 > b) b = $2} END {print n * f / (b - a)}')")
  done
  stop_server
  fps="$(printf '%s\n' "${agg[@]}" | median)"
  [[ "${n}" == 1 ]] && one="${fps}"
  awk -v n="${n}" -v f="${fps}" -v o="${one}" \
    'BEGIN {printf "sessions %d  aggregate fps %.1f  x%.2f of one session\n", n, f, f / o}'
done

# --- 3. RSS per idle session ---------------------------------------------------
IDLE=20
log "RSS with ${IDLE} idle sessions"
mkdir -p "${TMP}/two/image_0" "${TMP}/two/image_1"
for i in 0 1; do
  f="$(printf '%06d.png' "${i}")"
  ln -s "$(cd "${SEQ}" && pwd)/image_0/${f}" "${TMP}/two/image_0/${f}"
  ln -s "$(cd "${SEQ}" && pwd)/image_1/${f}" "${TMP}/two/image_1/${f}"
done
cp "${SEQ}/calib.txt" "${TMP}/two/"
head -n 2 "${SEQ}/times.txt" >"${TMP}/two/times.txt"
start_server --session_idle_timeout_s=3
"${BIN}/vo_client" stream --server="${ADDR}" --sequence="${TMP}/two" >/dev/null 2>&1
base="$(rss_kb "${SERVER_PID}")"
for s in $(seq 1 "${IDLE}"); do
  "${BIN}/vo_client" stream --server="${ADDR}" --sequence="${TMP}/two" --keep_session \
    >/dev/null 2>&1
done
held="$(rss_kb "${SERVER_PID}")"
for _ in $(seq 1 200); do
  n="$("${BIN}/vo_client" sessions --server="${ADDR}" --json 2>/dev/null | tail -n 1 |
    grep -o '"sessions": *[0-9]*' | sed 's/.*: *//')"
  [[ "${n}" == 0 ]] && break
  sleep 0.1
done
sleep 1
after="$(rss_kb "${SERVER_PID}")"
stop_server
awk -v b="${base}" -v h="${held}" -v a="${after}" -v n="${IDLE}" \
  'BEGIN {printf "server RSS: baseline %.1f MB, %d idle sessions %.1f MB (%.2f MB each), after eviction %.1f MB\n", b / 1024, n, h / 1024, (h - b) / 1024 / n, a / 1024}'

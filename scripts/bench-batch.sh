#!/usr/bin/env bash
# Batch scale-out benchmark: aggregate throughput (frames per second of wall
# time) of `vo_client batch` over synthetic sequences with 1, 2, 3, ...
# local vo_server processes on this machine (127.0.0.1 only).
#
#   1. renders the synthetic sequences once (`vo_client synth`, seeds 1..N)
#      into the data folder; later runs reuse them;
#   2. for each server count S: starts S vo_server processes (ephemeral
#      ports, --engine_threads=1 plus --server_flags), waits for health, then
#      runs `vo_client batch --servers=<all S>` over all the sequences --runs
#      times (batch streams one sequence per server at once by default),
#      checks every pose file is complete and identical to the first
#      configuration's, and stops the servers with SIGTERM (exit 0 expected);
#   3. prints a markdown table (median of the runs) with the date, machine,
#      load average and the exact commands, ready for docs/BENCHMARKS.md.
#
# Usage: scripts/bench-batch.sh [--servers=1,2,3] [--sequences=6] [--frames=60]
#          [--runs=3] [--bin=DIR] [--data=DIR] [--server_flags="..."]
#          [--batch_flags="..."]
#   --bin           folder with vo_server and vo_client (default build/bin)
#   --data          synthetic sequences (default /tmp/stereo-vo-bench-batch)
#   --server_flags  extra vo_server flags (default none; --engine_threads=1
#                   is always passed)
#   --batch_flags   extra vo_client batch flags (e.g. --parallel=2)
# Progress goes to stderr, the table to stdout.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SERVERS_LIST="1,2,3"
SEQUENCES=6
FRAMES=60
RUNS=3
BIN="${ROOT}/build/bin"
DATA="/tmp/stereo-vo-bench-batch"
SERVER_FLAGS=""
BATCH_FLAGS=""
for arg in "$@"; do
  case "${arg}" in
    --servers=*) SERVERS_LIST="${arg#*=}" ;;
    --sequences=*) SEQUENCES="${arg#*=}" ;;
    --frames=*) FRAMES="${arg#*=}" ;;
    --runs=*) RUNS="${arg#*=}" ;;
    --bin=*) BIN="${arg#*=}" ;;
    --data=*) DATA="${arg#*=}" ;;
    --server_flags=*) SERVER_FLAGS="${arg#*=}" ;;
    --batch_flags=*) BATCH_FLAGS="${arg#*=}" ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "bench-batch: unknown argument '${arg}' (see --help)" >&2; exit 2 ;;
  esac
done

log() { echo "[$(date '+%H:%M:%S')] bench-batch: $*" >&2; }
fail() { log "FAILED: $*"; exit 1; }
SERVER="${BIN}/vo_server"
CLIENT="${BIN}/vo_client"
[[ -x "${SERVER}" && -x "${CLIENT}" ]] || fail "no vo_server/vo_client in ${BIN} (run scripts/build.sh)"

TMP="$(mktemp -d "${TMPDIR:-/tmp}/stereo-vo-bench-batch.XXXXXX")"
PIDS=()
stop_servers() {
  local pid rc=0 code
  for pid in "${PIDS[@]}"; do kill -TERM "${pid}" 2>/dev/null || true; done
  for pid in "${PIDS[@]}"; do
    code=0
    wait "${pid}" || code=$?
    [[ ${code} -eq 0 ]] || { log "vo_server pid ${pid} exited ${code}"; rc=1; }
  done
  PIDS=()
  return "${rc}"
}
cleanup() {
  local rc=$?
  set +e
  [[ ${#PIDS[@]} -eq 0 ]] || stop_servers
  rm -rf "${TMP}"
  exit "${rc}"
}
trap cleanup EXIT

# --- 1. synthetic sequences, once -----------------------------------------
mkdir -p "${DATA}"
seq_dirs=()
for i in $(seq 1 "${SEQUENCES}"); do
  dir="${DATA}/synth_f${FRAMES}_s${i}"
  if [[ ! -f "${dir}/times.txt" || "$(wc -l < "${dir}/times.txt")" -ne "${FRAMES}" ]]; then
    log "rendering ${dir} (${FRAMES} frames, seed ${i})"
    rm -rf "${dir}"
    "${CLIENT}" synth --output="${dir}" --frames="${FRAMES}" --seed="${i}" > "${TMP}/synth.log" 2>&1 \
      || { cat "${TMP}/synth.log" >&2; fail "vo_client synth"; }
  fi
  seq_dirs+=("${dir}")
done
SEQ_ARG="$(IFS=,; echo "${seq_dirs[*]}")"
TOTAL_FRAMES=$(( SEQUENCES * FRAMES ))

median() { sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }

LOAD_BEFORE="$(cut -d' ' -f1-3 /proc/loadavg)"
START_DATE="$(date -u '+%Y-%m-%d %H:%M UTC')"
ROWS=()
REFERENCE=""
BASE_FPS=""
IFS=, read -r -a server_counts <<< "${SERVERS_LIST}"
for count in "${server_counts[@]}"; do
  # --- 2. S servers --------------------------------------------------------
  addresses=()
  for s in $(seq 1 "${count}"); do
    port_file="${TMP}/port.${count}.${s}"
    # shellcheck disable=SC2086  # SERVER_FLAGS is a list of flags
    "${SERVER}" --listen=127.0.0.1:0 --port_file="${port_file}" --engine_threads=1 ${SERVER_FLAGS} \
      > "${TMP}/server.${count}.${s}.log" 2>&1 &
    PIDS+=("$!")
    for _ in $(seq 1 100); do [[ -s "${port_file}" ]] && break; sleep 0.1; done
    [[ -s "${port_file}" ]] || fail "vo_server ${s} wrote no port file"
    address="127.0.0.1:$(cat "${port_file}")"
    for _ in $(seq 1 100); do
      "${CLIENT}" health --server="${address}" --rpc_timeout_s=1 >/dev/null 2>&1 && break
      sleep 0.1
    done
    [[ "$("${CLIENT}" health --server="${address}")" == "SERVING" ]] || fail "vo_server at ${address} not SERVING"
    addresses+=("${address}")
  done
  servers_arg="$(IFS=,; echo "${addresses[*]}")"
  fps_runs=()
  for run in $(seq 1 "${RUNS}"); do
    out="${TMP}/out.${count}.${run}"
    mkdir -p "${out}"
    t0="$(date +%s.%N)"
    # shellcheck disable=SC2086
    "${CLIENT}" batch --servers="${servers_arg}" --sequences="${SEQ_ARG}" --output_dir="${out}" \
      ${BATCH_FLAGS} > "${TMP}/batch.log" 2>&1 || { tail -20 "${TMP}/batch.log" >&2; fail "vo_client batch"; }
    t1="$(date +%s.%N)"
    for dir in "${seq_dirs[@]}"; do
      name="$(basename "${dir}")"
      [[ "$(wc -l < "${out}/${name}.txt")" -eq "${FRAMES}" ]] || fail "${out}/${name}.txt is incomplete"
      if [[ -n "${REFERENCE}" ]]; then
        cmp -s "${REFERENCE}/${name}.txt" "${out}/${name}.txt" || fail "${name}: poses differ from the first run"
      fi
    done
    [[ -n "${REFERENCE}" ]] || REFERENCE="${out}"
    fps="$(awk -v f="${TOTAL_FRAMES}" -v a="${t0}" -v b="${t1}" 'BEGIN { printf "%.1f", f / (b - a) }')"
    log "${count} server(s), run ${run}: ${TOTAL_FRAMES} frames in $(awk -v a="${t0}" -v b="${t1}" 'BEGIN { printf "%.2f", b - a }') s = ${fps} fps (load $(cut -d' ' -f1 /proc/loadavg))"
    fps_runs+=("${fps}")
  done
  stop_servers || fail "a vo_server did not exit 0 on SIGTERM"
  med="$(printf '%s\n' "${fps_runs[@]}" | median)"
  [[ -n "${BASE_FPS}" ]] || BASE_FPS="${med}"
  speedup="$(awk -v a="${med}" -v b="${BASE_FPS}" 'BEGIN { printf "%.2f", a / b }')"
  streams="${count}"
  [[ "${BATCH_FLAGS}" =~ --parallel=([1-9][0-9]*) ]] && streams="${BASH_REMATCH[1]}"
  ROWS+=("| ${count} | ${streams} | $(IFS=/; echo "${fps_runs[*]}" | sed 's#/# / #g') | **${med}** | ${speedup}x |")
done
LOAD_AFTER="$(cut -d' ' -f1-3 /proc/loadavg)"

# --- 3. the table ------------------------------------------------------------
cpu="$(awk -F': ' '/^model name/ { print $2; exit }' /proc/cpuinfo)"
mem="$(awk '/^MemTotal/ { printf "%.0f GB", $2 / 1048576 }' /proc/meminfo)"
cat <<EOF
Date: ${START_DATE}. Machine: $(nproc) cores (${cpu}), ${mem}, $(. /etc/os-release && echo "${PRETTY_NAME}").
Load average (1/5/15 min) before: ${LOAD_BEFORE}; after: ${LOAD_AFTER}.
Workload: ${SEQUENCES} synthetic sequences x ${FRAMES} frames (\`vo_client synth --frames=${FRAMES} --seed=1..${SEQUENCES}\`, 1241x376),
${TOTAL_FRAMES} frames per run; fps = ${TOTAL_FRAMES} / wall time of the whole \`vo_client batch\`; median of ${RUNS} runs.
Poses of every run are byte-identical to the first run's.

    scripts/bench-batch.sh --servers=${SERVERS_LIST} --sequences=${SEQUENCES} --frames=${FRAMES} --runs=${RUNS}${SERVER_FLAGS:+ --server_flags="${SERVER_FLAGS}"}${BATCH_FLAGS:+ --batch_flags="${BATCH_FLAGS}"}
    # per server:  vo_server --listen=127.0.0.1:0 --port_file=F --engine_threads=1${SERVER_FLAGS:+ ${SERVER_FLAGS}}
    # per run:     vo_client batch --servers=A1,...,AS --sequences=D1,...,D${SEQUENCES} --output_dir=OUT${BATCH_FLAGS:+ ${BATCH_FLAGS}}

| servers | streams at once | fps per run | median fps | vs 1 server |
|---|---|---|---|---|
EOF
printf '%s\n' "${ROWS[@]}"

#!/usr/bin/env bash
# Soak test of vo_server: N concurrent `vo_client stream` loops for a fixed
# time through a TCP proxy that drops connections at random, while the
# server's memory is sampled. Fails (exit 1) when a frame gets no pose, a
# client run fails, the server dies or does not exit cleanly, or the server's
# RSS grows beyond a bound.
#
#   scripts/soak.sh                                  10 min, 4 sessions
#   scripts/soak.sh --duration_s=60                  the CI run
#   scripts/soak.sh --duration_s=3600 --sessions=8 --frames=200
#
# Flags: --duration_s=S (600) time during which new client runs start; runs
# under way then finish, so the soak lasts a little longer. --sessions=N (4)
# concurrent clients. --frames=N (120) frames of the synthetic sequence every
# run streams. --seed=S (1) RNG seed of the disconnect schedule.
# --disconnect_interval_s=S (4) mean time between two dropped connections
# (0 = none). --rate_hz=F (0 = as fast as possible) per client.
# --rss_margin_mb=M (48) allowed RSS growth on top of the stored poses.
#
# How it works:
# - Builds build/ if there is no build yet, else brings vo_server and
#   vo_client up to date (a no-op after scripts/test.sh).
# - Renders the synthetic sequence once into build/soak-frames/<frames>/
#   (`vo_client synth`, KITTI layout with poses.txt) and reuses it, in later
#   soaks too.
# - Starts build/bin/vo_server on 127.0.0.1 with an ephemeral port
#   (--port_file) and scripts/soak_proxy.py in front of it. The proxy severs
#   one open connection at exponential intervals drawn from --seed; the
#   client's built-in reconnect resumes the same session and the server
#   replays what it already had (`vo_client stream` cannot resume a session
#   from a new process, so clients are not killed).
# - Every client loops `vo_client stream --json` (a new session per run,
#   closed at its end) until the duration is over.
# - Samples VmRSS and Threads of the server from /proc/<pid>/status every 2 s
#   into build/soak/rss.csv (elapsed_s,rss_kib,threads).
#
# The RSS check: the reference is the largest sample of the first quarter of
# the soak (every client has then streamed frames, so the engines' buffers,
# malloc arenas and gRPC's threads exist). The largest sample of the last
# quarter, and the sample after all clients ended, may exceed it by at most
# sessions x frames x 100 bytes (the poses the server stores for the open
# sessions; closed sessions free theirs) plus --rss_margin_mb (allocator
# fragmentation and thread caches). A leak of a few kB per frame or a
# session that is never freed exceeds it in a 10-minute soak; the 60 s CI
# run mostly catches gross leaks.
#
# Outputs in build/soak/: rss.csv, server.log, proxy.log, clients/<i>/ (the
# JSON line and log of every run).
set -euo pipefail

log() { echo "[$(date '+%Y-%m-%d %H:%M:%S')] soak: $*"; }

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"

DURATION_S=600
SESSIONS=4
FRAMES=120
SEED=1
DISCONNECT_INTERVAL_S=4
RATE_HZ=0
RSS_MARGIN_MB=48
SAMPLE_S=2
for arg in "$@"; do
  case "${arg}" in
    --duration_s=*) DURATION_S="${arg#*=}" ;;
    --sessions=*) SESSIONS="${arg#*=}" ;;
    --frames=*) FRAMES="${arg#*=}" ;;
    --seed=*) SEED="${arg#*=}" ;;
    --disconnect_interval_s=*) DISCONNECT_INTERVAL_S="${arg#*=}" ;;
    --rate_hz=*) RATE_HZ="${arg#*=}" ;;
    --rss_margin_mb=*) RSS_MARGIN_MB="${arg#*=}" ;;
    -h|--help) sed -n '2,48p' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "soak.sh: unknown argument '${arg}' (see --help)" >&2; exit 2 ;;
  esac
done
for value in "${DURATION_S}" "${SESSIONS}" "${FRAMES}" "${RSS_MARGIN_MB}"; do
  if ! [[ "${value}" =~ ^[1-9][0-9]*$ ]]; then
    echo "soak.sh: --duration_s, --sessions, --frames and --rss_margin_mb must be positive" \
         "integers, got '${value}'" >&2
    exit 2
  fi
done
if ! [[ "${SEED}" =~ ^[0-9]+$ ]]; then
  echo "soak.sh: --seed must be a non-negative integer, got '${SEED}'" >&2
  exit 2
fi
if ! [[ "${DISCONNECT_INTERVAL_S}" =~ ^[0-9]+(\.[0-9]+)?$ && "${RATE_HZ}" =~ ^[0-9]+(\.[0-9]+)?$ ]]; then
  echo "soak.sh: --disconnect_interval_s and --rate_hz must be numbers >= 0" >&2
  exit 2
fi

SERVER_BIN="${ROOT}/build/bin/vo_server"
CLIENT_BIN="${ROOT}/build/bin/vo_client"
PYTHON=/usr/bin/python3
WORK="${ROOT}/build/soak"
FRAMES_DIR="${ROOT}/build/soak-frames/${FRAMES}"

# --- build -------------------------------------------------------------------
if [[ ! -f build/CMakeCache.txt ]]; then
  log "no build/ yet: scripts/build.sh"
  scripts/build.sh
else
  log "bringing vo_server and vo_client up to date"
  cmake --build build -j"$(nproc)" --target vo_server vo_client >/dev/null
fi
for bin in "${SERVER_BIN}" "${CLIENT_BIN}"; do
  [[ -x "${bin}" ]] || { echo "soak.sh: ${bin} was not built" >&2; exit 1; }
done

# --- frames --------------------------------------------------------------------
if [[ ! -f "${FRAMES_DIR}/.complete" ]]; then
  log "rendering ${FRAMES} synthetic frames into ${FRAMES_DIR#"${ROOT}/"}"
  rm -rf "${FRAMES_DIR}"
  mkdir -p "$(dirname "${FRAMES_DIR}")"
  "${CLIENT_BIN}" synth --output="${FRAMES_DIR}" --frames="${FRAMES}" --seed=1 >/dev/null 2>&1
  touch "${FRAMES_DIR}/.complete"
else
  log "reusing ${FRAMES} synthetic frames in ${FRAMES_DIR#"${ROOT}/"}"
fi

# --- server, proxy, sampler ----------------------------------------------------
rm -rf "${WORK}"
mkdir -p "${WORK}/clients"
SERVER_PID=""
PROXY_PID=""
SAMPLER_PID=""
CLIENT_PIDS=()
cleanup() {
  for pid in "${CLIENT_PIDS[@]}" ${SAMPLER_PID} ${PROXY_PID} ${SERVER_PID}; do
    kill "${pid}" 2>/dev/null || true
  done
  wait 2>/dev/null || true
}
trap cleanup EXIT

wait_for_file() {  # file, pid that must stay alive, what
  local i
  for ((i = 0; i < 300; ++i)); do
    [[ -s "$1" ]] && return 0
    if ! kill -0 "$2" 2>/dev/null; then
      echo "soak.sh: $3 exited before it was ready" >&2
      return 1
    fi
    sleep 0.1
  done
  echo "soak.sh: $3 not ready after 30 s" >&2
  return 1
}

"${SERVER_BIN}" --listen=127.0.0.1:0 --port_file="${WORK}/server.port" \
  >"${WORK}/server.log" 2>&1 &
SERVER_PID=$!
wait_for_file "${WORK}/server.port" "${SERVER_PID}" vo_server || { tail -n 20 "${WORK}/server.log" >&2; exit 1; }
SERVER_PORT="$(cat "${WORK}/server.port")"

"${PYTHON}" "${ROOT}/scripts/soak_proxy.py" --target_port="${SERVER_PORT}" \
  --port_file="${WORK}/proxy.port" --seed="${SEED}" \
  --mean_interval_s="${DISCONNECT_INTERVAL_S}" >"${WORK}/proxy.log" 2>&1 &
PROXY_PID=$!
wait_for_file "${WORK}/proxy.port" "${PROXY_PID}" soak_proxy.py || { cat "${WORK}/proxy.log" >&2; exit 1; }
PROXY_PORT="$(cat "${WORK}/proxy.port")"
log "vo_server (pid ${SERVER_PID}) on 127.0.0.1:${SERVER_PORT}, proxy on 127.0.0.1:${PROXY_PORT}" \
    "(mean ${DISCONNECT_INTERVAL_S} s between disconnects, seed ${SEED})"

START_S="$(date +%s)"
END_S=$(( START_S + DURATION_S ))

sample_rss() {
  echo "elapsed_s,rss_kib,threads" >"${WORK}/rss.csv"
  while kill -0 "${SERVER_PID}" 2>/dev/null; do
    awk -v t="$(( $(date +%s) - START_S ))" \
      '/^VmRSS:/ {rss = $2} /^Threads:/ {th = $2} END {if (rss != "") print t "," rss "," th}' \
      "/proc/${SERVER_PID}/status" >>"${WORK}/rss.csv" 2>/dev/null || true
    sleep "${SAMPLE_S}"
  done
}
sample_rss &
SAMPLER_PID=$!

# --- clients -------------------------------------------------------------------
json_int() {  # key, file with vo_client's JSON line: the integer value, or 0
  local value
  value="$(sed -n "s/.*\"$1\": *\([0-9][0-9]*\).*/\1/p" "$2" 2>/dev/null | tail -n 1)"
  echo "${value:-0}"
}

# One loop per client; every run appends "runs frames_sent poses exit_code"
# data to clients/<i>/runs.txt.
client_loop() {
  local i="$1" dir="${WORK}/clients/$1" run=0 rc poses child
  mkdir -p "${dir}"
  while (( $(date +%s) < END_S )); do
    run=$(( run + 1 ))
    # In the background and waited for, so that the TERM of cleanup() reaches it.
    "${CLIENT_BIN}" stream --server="127.0.0.1:${PROXY_PORT}" --sequence="${FRAMES_DIR}" \
      --json --label="soak-${i}-${run}" --rate_hz="${RATE_HZ}" --max_reconnects=10 \
      --lengths=10,20 --output="${dir}/poses-${run}.txt" \
      >"${dir}/run-${run}.json" 2>"${dir}/run-${run}.log" &
    child=$!
    trap 'kill "${child}" 2>/dev/null; exit 1' TERM
    rc=0
    wait "${child}" || rc=$?
    trap - TERM
    poses=0
    if [[ -f "${dir}/poses-${run}.txt" ]]; then
      poses="$(wc -l <"${dir}/poses-${run}.txt")"
      rm -f "${dir}/poses-${run}.txt"
    fi
    # frames of the run, poses received, exit code, reconnects, replayed frames
    echo "${FRAMES} ${poses} ${rc} $(json_int reconnects "${dir}/run-${run}.json")" \
         "$(json_int replayed_frames "${dir}/run-${run}.json")" >>"${dir}/runs.txt"
    if [[ ${rc} -ne 0 ]]; then
      echo "[$(date '+%H:%M:%S')] soak: client ${i} run ${run} failed (exit ${rc}):" >&2
      tail -n 5 "${dir}/run-${run}.log" >&2
    fi
  done
}

log "${SESSIONS} clients streaming ${FRAMES} frames per run for ${DURATION_S} s"
for ((i = 1; i <= SESSIONS; ++i)); do
  client_loop "${i}" &
  CLIENT_PIDS+=($!)
done
for pid in "${CLIENT_PIDS[@]}"; do
  wait "${pid}" || true
done
CLIENT_PIDS=()
log "clients done after $(( $(date +%s) - START_S )) s"

# One more sample with every session closed, then stop the proxy and the server.
sleep "${SAMPLE_S}"
END_RSS_KIB="$(awk '/^VmRSS:/ {print $2}' "/proc/${SERVER_PID}/status" 2>/dev/null || echo "")"
server_alive=1
kill -0 "${SERVER_PID}" 2>/dev/null || server_alive=0
kill "${SAMPLER_PID}" 2>/dev/null || true
wait "${SAMPLER_PID}" 2>/dev/null || true
SAMPLER_PID=""
kill -TERM "${PROXY_PID}" 2>/dev/null || true
wait "${PROXY_PID}" 2>/dev/null || true
PROXY_PID=""
kill -TERM "${SERVER_PID}" 2>/dev/null || true
set +e
wait "${SERVER_PID}"
server_rc=$?
set -e
SERVER_PID=""

# --- summary -------------------------------------------------------------------
cat "${WORK}"/clients/*/runs.txt >"${WORK}/runs.txt" 2>/dev/null || true
# Lost: frames of a run without a pose in its trajectory file (a failed run
# writes none: all its frames count as lost). Extra: more poses than frames.
read -r RUNS SENT POSES LOST EXTRA FAILED RECONNECTS REPLAYED < <(awk '
  {runs++; sent += $1; poses += $2; if ($2 < $1) lost += $1 - $2; else extra += $2 - $1
   if ($3 != 0) failed++; rec += $4; rep += $5}
  END {printf "%d %d %d %d %d %d %d %d\n", runs, sent, poses, lost, extra, failed, rec, rep}' \
  "${WORK}/runs.txt")
read -r RSS_START RSS_MAX REF_KIB LATE_KIB < <(awk -F, -v d="${DURATION_S}" '
  NR == 1 {next}
  {t = $1; r = $2; if (n == 0) start = r; n++; if (r > max) max = r
   if (t <= d / 4 && r > ref) ref = r
   if (t >= d * 3 / 4 && r > late) late = r}
  END {printf "%d %d %d %d\n", start, max, ref, late}' "${WORK}/rss.csv")
[[ -n "${END_RSS_KIB}" ]] || END_RSS_KIB="${LATE_KIB}"
BOUND_KIB=$(( (SESSIONS * FRAMES * 100) / 1024 + RSS_MARGIN_MB * 1024 ))
GROWTH_KIB=$(( (LATE_KIB > END_RSS_KIB ? LATE_KIB : END_RSS_KIB) - REF_KIB ))
PROXY_SUMMARY="$(grep '^proxy:' "${WORK}/proxy.log" || echo 'proxy: no summary')"

mib() { awk -v k="$1" 'BEGIN {printf "%.1f MiB", k / 1024}'; }
echo "soak summary (${DURATION_S} s, ${SESSIONS} sessions, ${FRAMES} frames per run, seed ${SEED}):"
echo "  client runs        ${RUNS} (${FAILED} failed)"
echo "  frames sent        ${SENT}"
echo "  poses received     ${POSES}"
echo "  frames lost        ${LOST}"
echo "  errors             ${FAILED} failed runs, ${EXTRA} extra poses; server alive at end:" \
     "${server_alive}, exit ${server_rc}"
echo "  disconnects        ${PROXY_SUMMARY#proxy: }; client reconnects ${RECONNECTS}, replayed frames ${REPLAYED}"
echo "  server RSS         start $(mib "${RSS_START}"), end $(mib "${END_RSS_KIB}"), max $(mib "${RSS_MAX}")"
echo "  RSS growth         $(mib "${GROWTH_KIB}") after the first quarter ($(mib "${REF_KIB}")), bound $(mib "${BOUND_KIB}")"
echo "  samples            ${WORK#"${ROOT}/"}/rss.csv"

status=0
if [[ ${RUNS} -eq 0 ]]; then log "FAILED: no client run finished"; status=1; fi
if [[ ${LOST} -ne 0 ]]; then log "FAILED: ${LOST} frame(s) got no pose"; status=1; fi
if [[ ${EXTRA} -ne 0 ]]; then log "FAILED: ${EXTRA} pose(s) more than frames sent"; status=1; fi
if [[ ${FAILED} -ne 0 ]]; then log "FAILED: ${FAILED} client run(s) failed (see ${WORK#"${ROOT}/"}/clients/)"; status=1; fi
if [[ ${server_alive} -ne 1 || ${server_rc} -ne 0 ]]; then
  log "FAILED: vo_server died or exited with ${server_rc} (see ${WORK#"${ROOT}/"}/server.log)"
  tail -n 20 "${WORK}/server.log" >&2
  status=1
fi
if [[ ${GROWTH_KIB} -gt ${BOUND_KIB} ]]; then
  log "FAILED: server RSS grew by $(mib "${GROWTH_KIB}"), more than $(mib "${BOUND_KIB}")"
  status=1
fi
[[ ${status} -eq 0 ]] && log "done: no lost frames, no errors, RSS within bound"
exit "${status}"

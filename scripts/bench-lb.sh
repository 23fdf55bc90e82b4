#!/usr/bin/env bash
# Figures for docs/BENCHMARKS.md "Replicas behind HAProxy": vo_server
# replicas sharing a --checkpoint_dir behind HAProxy with the shipped
# deploy/haproxy/haproxy.cfg, on 127.0.0.1.
#   latency:    one robot at 10 Hz, direct and through the proxy (p50 / p99)
#   throughput: ROBOTS unpaced robots with 1, 2 and 3 replicas
#   failover:   ROBOTS robots at 10 Hz over 3 replicas, one SIGKILLed after
#               2 s, RUNS times: SIGKILL -> adoption elsewhere, and frames lost
# Usage: scripts/bench-lb.sh [--build=DIR] [--robots=N] [--runs=N] [--frames=N]
#          [--parts=latency,throughput,failover]
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${ROOT}/build"
ROBOTS=6
RUNS=3
FRAMES=60
PARTS=latency,throughput,failover
for arg in "$@"; do
  case "${arg}" in
    --build=*) BUILD="${arg#*=}" ;;
    --robots=*) ROBOTS="${arg#*=}" ;;
    --runs=*) RUNS="${arg#*=}" ;;
    --frames=*) FRAMES="${arg#*=}" ;;
    --parts=*) PARTS="${arg#*=}" ;;
    *) echo "bench-lb: unknown argument '${arg}'" >&2; exit 2 ;;
  esac
done
SERVER="${BUILD}/bin/vo_server"
CLIENT="${BUILD}/bin/vo_client"
TMP="$(mktemp -d "${TMPDIR:-/tmp}/stereo-vo-bench-lb.XXXXXX")"
PIDS=()
cleanup() {
  for pid in "${PIDS[@]}"; do kill -9 "${pid}" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "${TMP}"
}
trap cleanup EXIT
free_port() { /usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

"${CLIENT}" synth --output="${TMP}/drive" --frames="${FRAMES}" --seed=24 >/dev/null
"${CLIENT}" run --sequence="${TMP}/drive" --output="${TMP}/reference.txt" >/dev/null

# start_replicas N TAG: N servers sharing TMP/TAG.ckpt; addresses in REPLICAS.
start_replicas() {
  REPLICAS=()
  SERVER_PIDS=()
  for r in $(seq 1 "$1"); do
    rm -f "${TMP}/$2.r${r}.port"
    "${SERVER}" --listen=127.0.0.1:0 --port_file="${TMP}/$2.r${r}.port" --workers=1 \
      --engine_threads=1 --checkpoint_dir="${TMP}/$2.ckpt" --replica_id="r${r}" \
      2> "${TMP}/$2.r${r}.log" &
    PIDS+=($!)
    SERVER_PIDS+=($!)
  done
  for r in $(seq 1 "$1"); do
    for _ in $(seq 200); do [[ -s "${TMP}/$2.r${r}.port" ]] && break; sleep 0.05; done
    REPLICAS+=("127.0.0.1:$(cat "${TMP}/$2.r${r}.port")")
  done
}
# start_proxy: HAProxy over REPLICAS (fewer than 3 are repeated); sets LB.
start_proxy() {
  LB="127.0.0.1:$(free_port)"
  VO_LB_BIND="${LB}" VO_LB_STATS="127.0.0.1:$(free_port)" \
    VO_REPLICA_1="${REPLICAS[0]}" VO_REPLICA_2="${REPLICAS[1]:-${REPLICAS[0]}}" \
    VO_REPLICA_3="${REPLICAS[2]:-${REPLICAS[0]}}" \
    haproxy -db -f "${ROOT}/deploy/haproxy/haproxy.cfg" 2> "${TMP}/haproxy.log" &
  PROXY_PID=$!
  PIDS+=($!)
  for _ in $(seq 100); do "${CLIENT}" health --server="${LB}" --rpc_timeout_s=1 >/dev/null 2>&1 && break; sleep 0.1; done
}
stop_all() {
  for pid in "${PIDS[@]}"; do kill -9 "${pid}" 2>/dev/null || true; done
  wait 2>/dev/null || true
  PIDS=()
}
# robots TARGET RATE COUNT TAG: COUNT concurrent streams; JSON lines in TMP/TAG.*.json
robots() {
  local pids=()
  for i in $(seq 1 "$3"); do
    "${CLIENT}" stream --server="$1" --sequence="${TMP}/drive" --rate_hz="$2" --json \
      --output="${TMP}/$4.${i}.txt" --max_reconnects=30 > "${TMP}/$4.${i}.json" \
      2> "${TMP}/$4.${i}.err" &
    pids+=($!)
  done
  for pid in "${pids[@]}"; do wait "${pid}" || echo "robot ${pid} failed" >&2; done
}
want() { [[ ",${PARTS}," == *",$1,"* ]]; }
field() { /usr/bin/python3 -c 'import json,sys; print(json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])[sys.argv[2]])' "$1" "$2"; }

if want latency; then
echo "== latency (1 robot, 10 Hz, ${FRAMES} frames, 1 replica; added = latency minus Track time)"
start_replicas 1 lat
start_proxy
for pass in 1 2; do
  robots "${REPLICAS[0]}" 10 1 "direct${pass}"
  robots "${LB}" 10 1 "proxied${pass}"
  for path in direct proxied; do
    json="${TMP}/${path}${pass}.1.json"
    echo "pass ${pass} ${path}: latency p50 $(field "${json}" latency_p50_ms) ms, p99 $(field "${json}" latency_p99_ms) ms; added p50 $(field "${json}" added_latency_p50_ms) ms, p99 $(field "${json}" added_latency_p99_ms) ms"
  done
done
stop_all
fi

if want throughput; then
echo "== throughput (${ROBOTS} unpaced robots x ${FRAMES} frames; load before: $(cut -d' ' -f1-3 /proc/loadavg))"
for n in 1 2 3; do
  start_replicas "${n}" "tp${n}"
  start_proxy
  robots "${LB}" 0 "${ROBOTS}" "tp${n}"
  /usr/bin/python3 - "${TMP}" "tp${n}" "${ROBOTS}" "${n}" <<'PY'
import json, sys
tmp, tag, robots, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
rows = [json.loads(open(f"{tmp}/{tag}.{i}.json").read().strip().splitlines()[-1]) for i in range(1, robots + 1)]
frames = sum(r["frames"] for r in rows)
wall = max(r["last_answer_unix_s"] for r in rows) - min(r["first_send_unix_s"] for r in rows)
print(f"{n} replica(s): {frames} frames in {wall:.2f} s = {frames / wall:.1f} frames/s")
PY
  stop_all
done
fi

want failover || exit 0
echo "== failover (${ROBOTS} robots at 10 Hz, 3 replicas, one SIGKILLed after 2 s, ${RUNS} runs)"
for run in $(seq 1 "${RUNS}"); do
  start_replicas 3 "fo${run}"
  start_proxy
  robots "${LB}" 10 "${ROBOTS}" "fo${run}" &
  ROBOTS_PID=$!
  sleep 2
  kill -9 "${SERVER_PIDS[1]}"
  date +%s.%N > "${TMP}/fo${run}.killed"
  wait "${ROBOTS_PID}"
  stop_all
done
/usr/bin/python3 - "${TMP}" "${RUNS}" "${ROBOTS}" "${FRAMES}" <<'PY'
import datetime, json, re, statistics, sys
tmp, runs, robots, frames = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
reference = open(f"{tmp}/reference.txt").read()
gaps, lost, differ = [], 0, 0
for run in range(1, runs + 1):
    killed = float(open(f"{tmp}/fo{run}.killed").read())
    for r in (1, 3):
        for line in open(f"{tmp}/fo{run}.r{r}.log"):
            m = re.match(r"I(\d{8}) (\d\d:\d\d:\d\d\.\d+) .*adopted from its checkpoint", line)
            if m:
                t = datetime.datetime.strptime(m.group(1) + " " + m.group(2), "%Y%m%d %H:%M:%S.%f")
                gaps.append(t.replace(tzinfo=datetime.timezone.utc).timestamp() - killed)
    for i in range(1, robots + 1):
        poses = open(f"{tmp}/fo{run}.{i}.txt").read()
        lost += frames - poses.count("\n")
        differ += poses != reference
gaps.sort()
print(f"sessions adopted: {len(gaps)}; SIGKILL -> adopted elsewhere: "
      f"p50 {statistics.median(gaps):.2f} s, max {max(gaps):.2f} s" if gaps else "no adoption seen")
print(f"frames lost: {lost} of {runs * robots * frames}; trajectories differing from the in-process run: {differ}")
PY

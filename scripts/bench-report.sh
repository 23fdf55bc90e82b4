#!/usr/bin/env bash
# Regenerates the figure tables of docs/BENCHMARKS.md: runs the benchmark
# binaries in build/bin and replaces, for each part it runs, what stands
# between that part's markers in the output file
#   <!-- BEGIN bench-report:PART -->  ...  <!-- END bench-report:PART -->
# with a freshly measured table. Parts: accuracy, selfcal (deterministic),
# speed, run (whole run and peak RSS), service (scripts/bench-service.sh),
# batch (scripts/bench-batch.sh). Each table says its command, data, machine,
# commit and date. Not run in CI: the speed figures are wall-clock times and
# need an idle machine (several minutes in full).
#
#   scripts/bench-report.sh                 everything, into docs/BENCHMARKS.md
#   scripts/bench-report.sh --quick         one clip, stride 1, one speed run,
#                                           no service or batch part; writes
#                                           build/bench-report/BENCHMARKS.quick.md
#                                           (never the doc: quick figures are
#                                           not comparable)
# Options:
#   --bin=DIR       vo_bench_engine, vo_client (default build/bin)
#   --clips=LIST    NAME=DIR[@LENGTHS];... (default the two KITTI clips in
#                   ../shared/data, lengths 10,20,...,80; --quick: the bundled
#                   tests/data/kitti00_sample @5,10,15,20)
#   --strides=LIST  accuracy strides (default 1,2,3,4,5; --quick: 1)
#   --speed_runs=N  runs of `vo_bench_engine --repeat=3` per clip (default 5; --quick: 1)
#   --output=FILE   the markdown file whose marked section is replaced
#   --parts=LIST    the parts to run (default all six; --quick: accuracy,
#                   selfcal,speed,run). `--parts=accuracy,selfcal` is
#                   deterministic and can run on a busy machine.
# Progress goes to stderr. Exit 2 on a usage error or missing binary.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"

BIN="${ROOT}/build/bin"
QUICK=0
CLIPS=""
STRIDES=""
SPEED_RUNS=""
OUTPUT=""
PARTS=""
for arg in "$@"; do
  case "${arg}" in
    --quick) QUICK=1 ;;
    --bin=*) BIN="${arg#*=}" ;;
    --clips=*) CLIPS="${arg#*=}" ;;
    --strides=*) STRIDES="${arg#*=}" ;;
    --speed_runs=*) SPEED_RUNS="${arg#*=}" ;;
    --output=*) OUTPUT="${arg#*=}" ;;
    --parts=*) PARTS="${arg#*=}" ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "bench-report: unknown argument '${arg}' (see --help)" >&2; exit 2 ;;
  esac
done

DATA="${ROOT}/../shared/data"
LONG_LENGTHS="10,20,30,40,50,60,70,80"
if [[ "${QUICK}" -eq 1 ]]; then
  : "${CLIPS:=bundled clip (KITTI 00 frames 0-29)=${ROOT}/tests/data/kitti00_sample@5,10,15,20}"
  : "${STRIDES:=1}"
  : "${SPEED_RUNS:=1}"
  : "${OUTPUT:=${ROOT}/build/bench-report/BENCHMARKS.quick.md}"
  : "${PARTS:=accuracy,selfcal,speed,run}"
else
  : "${CLIPS:=seq 00 (frames 0-99)=${DATA}/kitti_seq00_0000-0099@${LONG_LENGTHS};seq 05 (frames 100-159)=${DATA}/kitti_seq05_0100-0159@${LONG_LENGTHS}}"
  : "${STRIDES:=1,2,3,4,5}"
  : "${SPEED_RUNS:=5}"
  : "${OUTPUT:=${ROOT}/docs/BENCHMARKS.md}"
  : "${PARTS:=accuracy,selfcal,speed,run,service,batch}"
fi
wants() { [[ ",${PARTS}," == *",$1,"* ]]; }
for part in ${PARTS//,/ }; do
  case "${part}" in
    accuracy|selfcal|speed|run|service|batch) ;;
    *) echo "bench-report: unknown part '${part}'" >&2; exit 2 ;;
  esac
done

for b in vo_bench_engine vo_client; do
  [[ -x "${BIN}/${b}" ]] || { echo "bench-report: ${BIN}/${b} missing; run scripts/build.sh" >&2; exit 2; }
done

TMP="$(mktemp -d /tmp/vo-bench-report.XXXXXX)"
trap 'rm -rf "${TMP}"' EXIT

log() { echo "[$(date '+%H:%M:%S')] bench-report: $*" >&2; }
median() { sort -g | awk '{v[NR] = $1} END {if (NR == 0) exit 1; if (NR % 2) print v[(NR + 1) / 2]; else printf "%.2f\n", (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
# The number after WORD on a vo_bench_engine line.
after() { grep -o "$2 [-0-9.e+]*" "$1" | sed -n 1p | awk '{print $2}'; }
# A number field of vo_client's last JSON line.
json_field() { tail -n 1 "$1" | grep -o "\"$2\": *[-0-9.e+]*" | sed -n 1p | sed 's/.*: *//'; }

# The commit the binaries were built from: that of the checkout holding --bin
# (build/bin of this checkout by default). Only code counts as a local change.
SRC="$(git -C "${BIN}" rev-parse --show-toplevel 2>/dev/null || echo "${ROOT}")"
COMMIT="$(git -C "${SRC}" rev-parse --short HEAD 2>/dev/null || echo unknown)"
if ! git -C "${SRC}" diff --quiet HEAD -- . ':(exclude)docs' ':(exclude)*.md' 2>/dev/null; then
  COMMIT="${COMMIT} (with local changes)"
fi
BIN_SHOWN="${BIN#"${SRC}/"}"
CPU="$(grep -m1 'model name' /proc/cpuinfo | sed 's/.*: //')"
OS="$(sed -n 's/^PRETTY_NAME="\(.*\)"$/\1/p' /etc/os-release)"
MACHINE="$(nproc) cores (${CPU}), $(awk '/MemTotal/ {printf "%.0f GB", $2 / 1048576}' /proc/meminfo), ${OS}"
stamp() {
  echo "Date $(date -u '+%Y-%m-%d %H:%M UTC'), commit ${COMMIT}, load $(cut -d' ' -f1-3 /proc/loadavg),"
  echo "${MACHINE}, binaries \`${BIN_SHOWN}\`$( [[ ${QUICK} -eq 1 ]] && echo ' (--quick: not comparable)')."
}

IFS=',' read -r -a STRIDE_LIST <<<"${STRIDES}"
IFS=';' read -r -a CLIP_LIST <<<"${CLIPS}"
for clip in "${CLIP_LIST[@]}"; do
  dir="${clip#*=}"; dir="${dir%@*}"
  [[ -d "${dir}" ]] || { echo "bench-report: clip folder ${dir} missing" >&2; exit 2; }
done

# --- Accuracy --------------------------------------------------------------
if wants accuracy; then
SECTION="${TMP}/accuracy.md"
log "accuracy: ${#CLIP_LIST[@]} clips x strides ${STRIDES}"
{
  echo "Deterministic (fixed RANSAC seed, same for any thread count). $(stamp)"
  echo
  echo "    build/bin/vo_bench_engine --sequence=CLIP --repeat=1 --stride=N --lengths=LENGTHS"
  echo
  echo "| clip | stride | lost | t_err % | r_err deg/m | ATE m | ATE aligned m | final m |"
  echo "|---|---|---|---|---|---|---|---|"
} >"${SECTION}"
for clip in "${CLIP_LIST[@]}"; do
  name="${clip%%=*}"; rest="${clip#*=}"; dir="${rest%@*}"; lengths="${rest##*@}"
  [[ "${rest}" == *@* ]] || lengths="${LONG_LENGTHS}"
  for s in "${STRIDE_LIST[@]}"; do
    out="${TMP}/acc.txt"
    "${BIN}/vo_bench_engine" --sequence="${dir}" --repeat=1 --stride="${s}" --lengths="${lengths}" >"${out}" 2>&1
    printf '| %s | %s | %s | %s | %s | %s | %s | %s |\n' "${name}" "${s}" "$(after "${out}" lost)" \
      "$(after "${out}" t_err)" "$(after "${out}" r_err)" "$(after "${out}" ATE)" \
      "$(after "${out}" 'ATE(aligned)')" "$(after "${out}" final)" >>"${SECTION}"
  done
done
fi

# --- Self-calibration -------------------------------------------------------
if wants selfcal; then
SECTION="${TMP}/selfcal.md"
log "self-calibration on/off"
{
  echo "Stride 1, t_err % / r_err deg/m, with both estimates (the defaults), without the"
  echo "disparity offset (\`--self_calibration=false\`), without radial k1"
  echo "(\`--radial_distortion=false\`), and without either. $(stamp)"
  echo
  echo "| clip | defaults | no offset | no k1 | neither | offset found px | k1 found |"
  echo "|---|---|---|---|---|---|---|"
} >"${SECTION}"
for clip in "${CLIP_LIST[@]}"; do
  name="${clip%%=*}"; rest="${clip#*=}"; dir="${rest%@*}"; lengths="${rest##*@}"
  [[ "${rest}" == *@* ]] || lengths="${LONG_LENGTHS}"
  row="| ${name}"
  for flags in "" "--self_calibration=false" "--radial_distortion=false" \
    "--self_calibration=false --radial_distortion=false"; do
    out="${TMP}/sc.txt"
    # shellcheck disable=SC2086  # flags is a list of words
    "${BIN}/vo_bench_engine" --sequence="${dir}" --repeat=1 --lengths="${lengths}" ${flags} >"${out}" 2>&1
    row="${row} | $(after "${out}" t_err) / $(after "${out}" r_err)"
    [[ -z "${flags}" ]] && cp "${out}" "${TMP}/sc_default.txt"
  done
  offset="$(grep -o 'offset at the end: [-0-9.]*' "${TMP}/sc_default.txt" | awk '{print $NF}')"
  k1="$(grep -o 'radial k1 [-0-9.]*' "${TMP}/sc_default.txt" | awk '{print $NF}')"
  echo "${row} | ${offset} | ${k1} |" >>"${SECTION}"
done
fi

# --- Speed -----------------------------------------------------------------
if wants speed; then
SECTION="${TMP}/speed.md"
log "speed: ${SPEED_RUNS} runs of --repeat=3 per clip"
{
  echo "Median \`Track()\` time per frame, images decoded before the timed loop (as in the peers'"
  echo "figures), ${SPEED_RUNS} run(s) of \`vo_bench_engine --sequence=CLIP --repeat=3\` per clip."
  echo "Stage columns are the median run's; the stages overlap on the engine's two threads, so"
  echo "they do not add up to the total. $(stamp)"
  echo
  echo "| clip | runs (ms/frame) | median | pyramid | detect | stereo | temporal | motion | median at stride 3 |"
  echo "|---|---|---|---|---|---|---|---|---|"
} >"${SECTION}"
for clip in "${CLIP_LIST[@]}"; do
  name="${clip%%=*}"; rest="${clip#*=}"; dir="${rest%@*}"; lengths="${rest##*@}"
  [[ "${rest}" == *@* ]] || lengths="${LONG_LENGTHS}"
  : >"${TMP}/runs.txt"
  for ((r = 1; r <= SPEED_RUNS; ++r)); do
    "${BIN}/vo_bench_engine" --sequence="${dir}" --repeat=3 --lengths="${lengths}" >"${TMP}/speed.${r}" 2>&1
    echo "$(after "${TMP}/speed.${r}" total) ${r}" >>"${TMP}/runs.txt"
  done
  med="$(awk '{print $1}' "${TMP}/runs.txt" | median)"
  # The run closest to the median gives the stage columns.
  mid="$(awk -v m="${med}" '{d = $1 - m; if (d < 0) d = -d; print d, $2}' "${TMP}/runs.txt" | sort -g | sed -n '1p' | awk '{print $2}')"
  f="${TMP}/speed.${mid}"
  runs="$(awk '{print $1}' "${TMP}/runs.txt" | paste -sd, - | sed 's/,/, /g')"
  "${BIN}/vo_bench_engine" --sequence="${dir}" --repeat=3 --stride=3 --lengths="${lengths}" >"${TMP}/speed3" 2>&1
  printf '| %s | %s | **%s** | %s | %s | %s | %s | %s | %s |\n' "${name}" "${runs}" "${med}" \
    "$(after "${f}" pyramid)" "$(after "${f}" detect)" "$(after "${f}" stereo)" \
    "$(after "${f}" temporal)" "$(after "${f}" motion)" "$(after "${TMP}/speed3" total)" >>"${SECTION}"
done
fi

# --- Whole run and memory ---------------------------------------------------
if wants run; then
SECTION="${TMP}/run.md"
first="${CLIP_LIST[0]}"
fname="${first%%=*}"; frest="${first#*=}"; fdir="${frest%@*}"; flengths="${frest##*@}"
[[ "${frest}" == *@* ]] || flengths="${LONG_LENGTHS}"
log "whole run and peak RSS on ${fname}"
/usr/bin/time -v "${BIN}/vo_client" run --sequence="${fdir}" --lengths="${flengths}" --json \
  >"${TMP}/run.json" 2>"${TMP}/run.time"
rss_mb="$(awk -F: '/Maximum resident set size/ {printf "%.1f", $2 / 1024}' "${TMP}/run.time")"
{
  echo "\`/usr/bin/time -v build/bin/vo_client run --sequence=CLIP --json\` on ${fname} (PNG decoding"
  echo "on a producer thread, sharing the cores). $(stamp)"
  echo
  echo "| clip | frames | median \`Track()\` ms | median decode ms | fps | peak RSS MB |"
  echo "|---|---|---|---|---|---|"
  printf '| %s | %s | %.2f | %.2f | %.1f | %s |\n' "${fname}" "$(json_field "${TMP}/run.json" frames)" \
    "$(json_field "${TMP}/run.json" median_ms_per_frame)" "$(json_field "${TMP}/run.json" median_decode_ms)" \
    "$(json_field "${TMP}/run.json" fps)" "${rss_mb}"
} >"${SECTION}"
fi

# --- Service and batch ------------------------------------------------------
if wants service; then
  log "service: scripts/bench-service.sh"
  {
    echo "\`scripts/bench-service.sh\` (its own vo_server on 127.0.0.1, median of 3 runs), as printed."
    stamp
    echo
    "${ROOT}/scripts/bench-service.sh" 2>/dev/null | sed 's/^/    /'
  } >"${TMP}/service.md"
fi
if wants batch; then
  log "batch: scripts/bench-batch.sh"
  {
    echo "\`scripts/bench-batch.sh\` with its defaults, as printed:"
    echo
    "${ROOT}/scripts/bench-batch.sh" --bin="${BIN}" 2>/dev/null
  } >"${TMP}/batch.md"
fi

# --- Splice into the output -------------------------------------------------
mkdir -p "$(dirname "${OUTPUT}")"
if [[ "${QUICK}" -eq 1 && ! -f "${OUTPUT}" ]]; then
  cp "${ROOT}/docs/BENCHMARKS.md" "${OUTPUT}"
fi
touch "${OUTPUT}"
for part in ${PARTS//,/ }; do
  begin="<!-- BEGIN bench-report:${part} -->"
  end="<!-- END bench-report:${part} -->"
  if grep -qxF "${begin}" "${OUTPUT}" && grep -qxF "${end}" "${OUTPUT}"; then
    awk -v begin="${begin}" -v end="${end}" -v table="${TMP}/${part}.md" '
      $0 == begin { print; while ((getline line < table) > 0) print line; skip = 1; next }
      $0 == end { skip = 0 }
      !skip { print }' "${OUTPUT}" >"${TMP}/out.md"
    mv "${TMP}/out.md" "${OUTPUT}"
  else
    { echo; echo "${begin}"; cat "${TMP}/${part}.md"; echo "${end}"; } >>"${OUTPUT}"
  fi
done
log "wrote ${OUTPUT} (${PARTS})"

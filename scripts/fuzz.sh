#!/usr/bin/env bash
# Builds the libFuzzer targets of tests/fuzz/ with clang into build-fuzz/ (a
# standalone CMake project; the main build is not touched) and runs each one
# for a bounded time from its committed seed corpus. Fails when any target
# crashes, times out on one input, runs out of memory or breaks an invariant.
#
#   scripts/fuzz.sh                      every target, 20 s each (the CI run)
#   scripts/fuzz.sh --seconds=600        longer runs by hand
#   scripts/fuzz.sh --seconds=60 fuzz_frame fuzz_trajectory
#
# New inputs found during a run go to build-fuzz/corpus/<target>/ (never into
# the committed tests/fuzz/corpus/); a failing input is saved as
# build-fuzz/artifacts/<target>/crash-* (or timeout-*, oom-*) and the log as
# build-fuzz/logs/<target>.log. Reproduce with
#   build-fuzz/bin/<target> build-fuzz/artifacts/<target>/crash-...
# and add the input as a regression test (see docs/ROBUSTNESS.md).
set -euo pipefail

log() { echo "[$(date '+%Y-%m-%d %H:%M:%S')] fuzz: $*"; }

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${ROOT}/build-fuzz"
SECONDS_PER_TARGET=20
ALL_TARGETS=(fuzz_kitti_calibration fuzz_stereo_yaml fuzz_trajectory fuzz_image_decode fuzz_frame
             fuzz_session_config fuzz_engine_state)
TARGETS=()

for arg in "$@"; do
  case "${arg}" in
    --seconds=*) SECONDS_PER_TARGET="${arg#--seconds=}" ;;
    -h|--help) sed -n '2,17p' "${BASH_SOURCE[0]}"; exit 0 ;;
    fuzz_*) TARGETS+=("${arg}") ;;
    *) echo "fuzz.sh: unknown argument '${arg}' (see --help)" >&2; exit 2 ;;
  esac
done
if ! [[ "${SECONDS_PER_TARGET}" =~ ^[1-9][0-9]*$ ]]; then
  echo "fuzz.sh: --seconds must be a positive integer, got '${SECONDS_PER_TARGET}'" >&2
  exit 2
fi
if [[ ${#TARGETS[@]} -eq 0 ]]; then TARGETS=("${ALL_TARGETS[@]}"); fi

# The build packages plus clang and libclang-rt-14-dev (libFuzzer, the
# sanitizer runtimes); only what is missing is installed.
"${ROOT}/scripts/setup.sh" --fuzz
if ! command -v clang++ >/dev/null; then
  echo "fuzz.sh: clang++ not found; apt-get install -y clang libclang-rt-14-dev" >&2
  exit 1
fi

# Two jobs at most: the machine's cores are shared.
JOBS=2
log "configure (build-fuzz/, clang, -fsanitize=fuzzer,address,undefined)"
CXX=clang++ cmake -S "${ROOT}/tests/fuzz" -B "${BUILD}" -DVO_SOURCE="${ROOT}" >/dev/null
log "compile with ${JOBS} jobs"
cmake --build "${BUILD}" -j"${JOBS}" --target "${TARGETS[@]}"

# OpenCV decodes images of up to 2^30 pixels by default, so a 137-byte JPEG
# header claiming 1073x64447 costs seconds of decoding and looks like a hang.
# vo::DecodeGrayImage leaves size limits to its callers (the server checks the
# PNG/JPEG header against the calibration before decoding); give the codecs
# the server's default --max_image_pixels instead.
export OPENCV_IO_MAX_IMAGE_PIXELS="${OPENCV_IO_MAX_IMAGE_PIXELS:-4194304}"

mkdir -p "${BUILD}/logs"
failed=()
summary=()
for target in "${TARGETS[@]}"; do
  seeds="${ROOT}/tests/fuzz/corpus/${target}"
  work="${BUILD}/corpus/${target}"
  artifacts="${BUILD}/artifacts/${target}/"
  target_log="${BUILD}/logs/${target}.log"
  if [[ ! -x "${BUILD}/bin/${target}" ]]; then
    log "${target}: not built (no server sources?), skipped"
    summary+=("${target}: skipped")
    continue
  fi
  mkdir -p "${work}" "${artifacts}"
  log "${target}: ${SECONDS_PER_TARGET} s from ${seeds#"${ROOT}/"}"
  extra=()
  if [[ "${target}" == fuzz_stereo_yaml ]]; then
    # Debian's OpenCV 4.6 cv::FileStorage never returns on some malformed YAML
    # (tests/fuzz/known_issues/): fork mode records such hangs as timeout-*
    # artifacts without stopping or failing the run. Crashes, leaks and broken
    # invariants still fail it.
    extra=(-fork=1 -ignore_timeouts=1)
  fi
  # Artifacts written by this run are newer than the stamp (an input that hung
  # before keeps its name: counting files would miss it).
  stamp="${BUILD}/logs/${target}.start"
  touch "${stamp}"
  # The first folder receives new inputs; the seed folder is only read.
  # -timeout: one input taking 10 s is a hang. -rss_limit_mb also caps a
  # single allocation (malloc_limit_mb defaults to it).
  set +e
  nice -n 10 "${BUILD}/bin/${target}" "${extra[@]}" \
    -max_total_time="${SECONDS_PER_TARGET}" -timeout=10 -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="${artifacts}" \
    "${work}" "${seeds}" >"${target_log}" 2>&1
  rc=$?
  set -e
  execs="$(grep -o 'stat::number_of_executed_units: *[0-9]*' "${target_log}" | grep -o '[0-9]*$' || true)"
  if [[ -z "${execs}" ]]; then  # fork mode: the last "#N: cov: ..." line
    execs="$(grep -Eo '^#[0-9]+: cov' "${target_log}" | tail -n 1 | grep -Eo '[0-9]+' || true)"
  fi
  cov="$(grep -Eo 'cov: [0-9]+ ft: [0-9]+' "${target_log}" | tail -n 1 || true)"
  timeouts="$(find "${artifacts}" -name 'timeout-*' -newer "${stamp}" | wc -l)"
  if [[ ${timeouts} -gt 0 ]]; then
    log "${target}: WARNING: ${timeouts} hanging input(s) recorded in ${artifacts#"${ROOT}/"}"
  fi
  # Fork mode checks -max_total_time before -ignore_timeouts: when the job
  # that ends the run was stopped by -timeout, the parent exits with the
  # timeout exit code (70) although the hang is ignored. A crash, leak or
  # broken invariant exits with another code (ASan 1, libFuzzer 77/-error_exitcode).
  if [[ ${#extra[@]} -gt 0 && ${rc} -eq 70 && ${timeouts} -gt 0 ]] &&
     grep -q '^INFO: fuzzed for .* wrapping up soon' "${target_log}"; then
    log "${target}: the last fork job hung (ignored timeout), not a failure"
    rc=0
  fi
  if [[ ${rc} -ne 0 ]]; then
    log "${target}: FAILED (exit ${rc}); last lines of ${target_log#"${ROOT}/"}:"
    grep -v '^libpng\|^Corrupt JPEG\|^Premature end of JPEG' "${target_log}" | tail -n 40 >&2
    ls -1 "${artifacts}" >&2 || true
    failed+=("${target}")
    summary+=("${target}: FAILED, ${execs:-?} executions")
  else
    log "${target}: ok, ${execs:-?} executions, ${cov:-no coverage line}"
    summary+=("${target}: ok, ${execs:-?} executions in ${SECONDS_PER_TARGET} s, ${cov}")
  fi
done

log "summary:"
for line in "${summary[@]}"; do echo "  ${line}"; done
if [[ ${#failed[@]} -gt 0 ]]; then
  log "FAILED: ${failed[*]}"
  exit 1
fi
log "done: no crashes"

#!/usr/bin/env bash
# build.sh, then runs every test with CTest. Extra arguments go to ctest, e.g.
#   scripts/test.sh -R client/      scripts/test.sh -L core
#
# Sanitizer builds, each in its own folder (the Release build/ is not touched):
#   scripts/test.sh --sanitize=address   ASan+UBSan in build-asan/: the core,
#                                        client and server tests except slow ones
#   scripts/test.sh --sanitize=thread    TSan in build-tsan/: the server unit
#                                        tests that make no RPC, with
#                                        tests/tsan.supp (see docs/ROBUSTNESS.md);
#                                        builds only what those tests run
# "slow" tests are listed in VO_SLOW_TESTS in CMakeLists.txt (long accuracy
# and end-to-end runs); the plain run includes them.
# Extra arguments still go to ctest, e.g. scripts/test.sh --sanitize=address -L core
set -euo pipefail

log() { echo "[$(date '+%Y-%m-%d %H:%M:%S')] test: $*"; }

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"

SANITIZE=""
CTEST_ARGS=()
for arg in "$@"; do
  case "${arg}" in
    --sanitize=*) SANITIZE="${arg#--sanitize=}" ;;
    *) CTEST_ARGS+=("${arg}") ;;
  esac
done

log "setup (with the test-only packages)"
scripts/setup.sh --tests

if [[ -z "${SANITIZE}" ]]; then
  log "build"
  scripts/build.sh
  log "ctest"
  ctest --test-dir build --output-on-failure -j2 "${CTEST_ARGS[@]}"
  log "done: all tests passed"
  exit 0
fi

BUILD_TARGETS=()
TARGET_EXCLUDE=""
case "${SANITIZE}" in
  address)
    BUILD_DIR=build-asan
    # The unit and service tests (core, client, server). The e2e tests start
    # real processes and mostly re-run the same code paths; under ASan they
    # would double the stage for little more coverage (CI budget).
    LABELS=(-L 'core|wire|client|server' -LE slow)
    BUILD_TARGETS=(vo_server vo_client)
    TARGET_PATTERN='^(core|wire|client|server)_[a-z0-9_]+_test$'
    # halt_on_error: the first finding fails the test. detect_leaks: LSan runs
    # at exit of every test binary. UBSan findings abort too (the build uses
    # -fno-sanitize-recover=undefined).
    export ASAN_OPTIONS="${ASAN_OPTIONS:-halt_on_error=1:detect_leaks=1:check_initialization_order=1:strict_init_order=1:detect_stack_use_after_return=1}"
    export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
    ;;
  thread)
    BUILD_DIR=build-tsan
    # The server's own concurrency (worker pool, sessions, registry,
    # checkpoints, metrics, auth, TLS files) through its unit tests. Tests
    # that make RPCs (vo_service*, the affinity service, e2e) are left out:
    # Debian's gRPC and protobuf are not instrumented, so TSan cannot see the
    # hand-offs inside them and reports thousands of races in their header
    # code (docs/ROBUSTNESS.md, "What TSan cannot see"). They run under ASan.
    LABELS=(-L server -LE slow
            -E '^server/(vo_service_test|vo_service_auth_test)\.|^server/replica_map_test\.AffinityServiceTest\.')
    TARGET_PATTERN='^server_[a-z0-9_]+_test$'
    TARGET_EXCLUDE='^server_(vo_service_test|vo_service_auth_test)$'
    # Debian's absl, gRPC, OpenCV and TBB are not instrumented; the
    # suppressions are limited to reports inside those libraries.
    export TSAN_OPTIONS="${TSAN_OPTIONS:-halt_on_error=1:second_deadlock_stack=1:suppressions=${ROOT}/tests/tsan.supp}"
    # OpenCV's own thread pool synchronises in uninstrumented code: run its
    # parallel_for_ loops on the calling thread.
    export OPENCV_FOR_THREADS_NUM=1
    ;;
  *)
    echo "test.sh: --sanitize must be 'address' or 'thread', got '${SANITIZE}'" >&2
    exit 2
    ;;
esac

log "setup"
scripts/setup.sh
log "configure (${BUILD_DIR}/, -DVO_SANITIZE=${SANITIZE})"
# RelWithDebInfo with -g1: optimised enough for the tests' time limits, and
# line tables for the sanitizer reports without the full debug information,
# which costs compile and link time (CI budget) and which reports do not use.
# No benchmarks: they are not run here.
cmake -S . -B "${BUILD_DIR}" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DVO_SANITIZE="${SANITIZE}" \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" -DVO_BUILD_BENCH=OFF
if [[ -n "${TARGET_PATTERN}" ]]; then
  # Test targets by name, from the generator's list of targets.
  mapfile -t test_targets < <(cmake --build "${BUILD_DIR}" --target help |
                              awk '{print $2}' | grep -E "${TARGET_PATTERN}" |
                              grep -vE "${TARGET_EXCLUDE:-^$}" || true)
  BUILD_TARGETS+=("${test_targets[@]}")
  log "compile ${#BUILD_TARGETS[@]} targets with $(nproc) jobs: ${BUILD_TARGETS[*]}"
  cmake --build "${BUILD_DIR}" -j"$(nproc)" --target "${BUILD_TARGETS[@]}"
else
  log "compile with $(nproc) jobs"
  cmake --build "${BUILD_DIR}" -j"$(nproc)"
fi
log "ctest ${LABELS[*]}"
ctest --test-dir "${BUILD_DIR}" --output-on-failure -j2 "${LABELS[@]}" "${CTEST_ARGS[@]}"
log "done: all tests passed under ${SANITIZE} sanitizer"

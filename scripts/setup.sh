#!/usr/bin/env bash
# Installs the Debian 12 packages stereo-vo needs to build, test and run, and
# only those that are missing (checked with dpkg-query), so a second run does
# nothing. Runs as root (or through sudo when that is available).
#
#   scripts/setup.sh          build and run, and the C++ tests (g++ also does ASan/UBSan/TSan)
#   scripts/setup.sh --fuzz   also clang and its runtimes (libFuzzer), for
#                             scripts/fuzz.sh
#   scripts/setup.sh --format also clang-format, for scripts/check-format.sh
#   scripts/setup.sh --tests  also what only the tests need (scripts/test.sh)
set -euo pipefail

log() { echo "[$(date '+%Y-%m-%d %H:%M:%S')] setup: $*"; }

PACKAGES=(
  build-essential cmake pkg-config
  libopencv-dev libeigen3-dev libabsl-dev libgoogle-glog-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler grpc-proto
  libcpp-httplib-dev python3-grpcio python3-protobuf
  libwebsocketpp-dev libasio-dev nlohmann-json3-dev
)
# What only the tests use (scripts/test.sh asks for these): the Python client
# package's tests and its offline pip install, and the certificates the TLS
# tests make, the browser of the web page test and HAProxy for the
# load-balancer tests (deploy/haproxy). Not in the container's build stage,
# which runs setup.sh plainly.
TEST_PACKAGES=(
  python3-numpy python3-pytest python3-pip python3-setuptools python3-wheel python3-venv openssl
  chromium  # the web view's browser test (tests/web, with puppeteer-core from npm)
  haproxy
)
for arg in "$@"; do
  case "${arg}" in
    --fuzz) PACKAGES+=(clang libclang-rt-14-dev) ;;
    --format) PACKAGES+=(clang-format git) ;;
    --tests) PACKAGES+=("${TEST_PACKAGES[@]}") ;;
    *) echo "setup.sh: unknown argument '${arg}' (--fuzz, --format, --tests or nothing)" >&2; exit 2 ;;
  esac
done

log "checking ${#PACKAGES[@]} packages"
missing=()
for package in "${PACKAGES[@]}"; do
  status="$(dpkg-query -W -f='${Status}' "${package}" 2>/dev/null || true)"
  if [[ "${status}" != "install ok installed" ]]; then
    missing+=("${package}")
  fi
done

if [[ ${#missing[@]} -eq 0 ]]; then
  log "all packages present, nothing to install"
  exit 0
fi

SUDO=()
if [[ "$(id -u)" -ne 0 ]]; then
  if command -v sudo >/dev/null 2>&1; then
    SUDO=(sudo)
  else
    echo "setup: missing packages (${missing[*]}) and not root; rerun as root" >&2
    exit 1
  fi
fi

export DEBIAN_FRONTEND=noninteractive
log "apt-get update (missing: ${missing[*]})"
"${SUDO[@]}" apt-get update -q
log "apt-get install ${#missing[@]} packages"
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive \
  apt-get install -y -q --no-install-recommends "${missing[@]}"
log "done"

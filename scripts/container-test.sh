#!/usr/bin/env bash
# Builds the stereo-vo container image (deploy/Dockerfile) with podman and
# tests it for real, on this machine only (127.0.0.1):
#
#   1. makes the Debian 12 base image itself (no registry is reachable): a
#      debootstrap minbase tarball cached in the cache folder, imported into
#      podman storage that lives in the same folder (never the system's);
#   2. builds the image (the build-deps stage, toolchain and -dev packages,
#      is kept tagged as a cache: a source change recompiles, >= 4.5 min on
#      2 idle cores, but does not download ~1 GB of packages again); the
#      runtime stage copies the binaries' library closure, no apt-get;
#   3. checks the image: non-root user, exposed port, HEALTHCHECK, size;
#   4. runs it with the gRPC port published on 127.0.0.1 (an ephemeral host
#      port), waits for `vo_client health`, runs the image's own HEALTHCHECK;
#   5. streams a sequence with the host's `vo_client stream` and compares the
#      poses byte for byte, the frame count and the score with the host's
#      in-process `vo_client run`;
#   6. sends SIGTERM and checks the server exits 0 after draining;
#   7. runs the Kubernetes manifests' Deployment and batch pod spec with
#      `podman kube play` (scripts/k8s-check.sh --play);
#   8. removes what it made: containers, the test image, dangling images,
#      pods, networks (their definitions live in the cache folder, not in
#      /etc/containers), temporary folders, and the iptables chains, IP
#      forwarding and /run state netavark leaves behind. The base image and
#      the build-deps image stay (tagged caches, --purge removes them too).
#   Measured times (cold: 26.5 min on this shared machine, warm 8.3 min) and
#   the image size are in docs/BENCHMARKS.md, section "Container".
#
# Usage: scripts/container-test.sh [--skip-tests] [--client=PATH]
#          [--sequence=DIR] [--cache=DIR] [--keep-image] [--no-kube-play]
#          [--keep-cache] [--purge] [--max-size-mb=N]
#   --skip-tests   build with SKIP_TESTS=1 (CI: the unit tests already ran)
#   --client       host vo_client (default build/bin/vo_client)
#   --sequence     KITTI-layout sequence to stream (default tests/data/kitti00_sample)
#   --cache        podman storage and base tarball (default build/container-cache,
#                  or $VO_CONTAINER_CACHE)
#   --keep-image   leave localhost/stereo-vo:test in the cache's storage
#   --keep-cache   keep the dangling build-stage layers (a source-only change
#                  then recompiles only what changed; they are pruned by default)
#   --purge        remove the cached base and build-deps images afterwards
#   --max-size-mb  fail when the runtime image is bigger (default 350)
#   --no-kube-play skip step 7
# Prints a timestamp and duration per stage; exits non-zero on any failure.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SCRIPT_START="$(date +%s)"

log() { echo "[$(date '+%Y-%m-%d %H:%M:%S')] container-test: $*"; }
fail() { log "FAILED: $*"; exit 1; }

STAGE_NAME=""
STAGE_START=0
stage() {
  stage_end
  STAGE_NAME="$1"
  STAGE_START="$(date +%s)"
  log "stage '${STAGE_NAME}' started"
}
STAGE_TIMES=()
stage_end() {
  if [[ -n "${STAGE_NAME}" ]]; then
    local took=$(( $(date +%s) - STAGE_START ))
    log "stage '${STAGE_NAME}' passed in ${took} s"
    STAGE_TIMES+=("$(printf '%-32s %5d s' "${STAGE_NAME}" "${took}")")
    STAGE_NAME=""
  fi
}

SKIP_TESTS=0
CLIENT="${ROOT}/build/bin/vo_client"
SEQUENCE="${ROOT}/tests/data/kitti00_sample"
CACHE="${VO_CONTAINER_CACHE:-${ROOT}/build/container-cache}"
KEEP_IMAGE=0
KEEP_CACHE=0
KUBE_PLAY=1
PURGE=0
MAX_SIZE_MB=350
for arg in "$@"; do
  case "${arg}" in
    --skip-tests) SKIP_TESTS=1 ;;
    --client=*) CLIENT="${arg#*=}" ;;
    --sequence=*) SEQUENCE="${arg#*=}" ;;
    --cache=*) CACHE="${arg#*=}" ;;
    --keep-image) KEEP_IMAGE=1 ;;
    --keep-cache) KEEP_CACHE=1 ;;
    --no-kube-play) KUBE_PLAY=0 ;;
    --purge) PURGE=1 ;;
    --max-size-mb=*) MAX_SIZE_MB="${arg#*=}" ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "container-test: unknown argument '${arg}' (see --help)" >&2; exit 2 ;;
  esac
done

BASE_IMAGE="localhost/debian:bookworm-minbase"
BASE_TARBALL="${CACHE}/debian-bookworm-minbase.tar"
DEPS_IMAGE="localhost/stereo-vo-build-deps:cache"
IMAGE="localhost/stereo-vo:test"
CONTAINER="stereo-vo-container-test"
# Kept small and fixed so a crashed earlier run's leftovers are found and removed.
TMP="$(mktemp -d "${TMPDIR:-/tmp}/stereo-vo-container-test.XXXXXX")"

# --- podman, configured to keep everything under ${CACHE} --------------------
mkdir -p "${CACHE}"
CACHE="$(cd "${CACHE}" && pwd)"
# One run per cache at a time: the cleanup prunes images a second run's
# build may be using.
exec 9> "${CACHE}/container-test.lock"
flock -n 9 || { rm -rf "${TMP}"; echo "container-test: another run holds ${CACHE}/container-test.lock" >&2; exit 1; }
export CONTAINERS_CONF="${CACHE}/containers.conf"
export CONTAINERS_STORAGE_CONF="${CACHE}/storage.conf"
# runc: crun fails on this host's hybrid cgroups. Lower ulimits: podman's
# defaults exceed what this kernel allows the sandbox. No systemd here:
# cgroupfs and file events.
cat > "${CONTAINERS_CONF}" <<EOF
[containers]
default_ulimits = ["nofile=20000:20000", "nproc=32768:32768"]
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
tmp_dir = "${CACHE}/run/libpod"
[network]
network_backend = "netavark"
network_config_dir = "${CACHE}/networks"
EOF
cat > "${CONTAINERS_STORAGE_CONF}" <<EOF
[storage]
driver = "overlay"
graphroot = "${CACHE}/storage"
runroot = "${CACHE}/run/storage"
EOF

# netavark (podman's network backend) adds iptables chains, turns on IP
# forwarding and keeps state in /run/containers/networks, and leaves all of
# it behind when the last container goes. Undo what this run created, and
# only when no container network is in use any more.
NET_HAD_RULES=0
iptables -t nat -S 2>/dev/null | grep NETAVARK >/dev/null && NET_HAD_RULES=1
NET_IP_FORWARD="$(cat /proc/sys/net/ipv4/ip_forward)"
NET_HAD_RUN_DIR=0
[[ -e /run/containers/networks ]] && NET_HAD_RUN_DIR=1
# runc's state root and the netns mount folder, left empty after a run.
NEW_RUN_DIRS=()
for dir in /run/runc /run/netns; do [[ -e "${dir}" ]] || NEW_RUN_DIRS+=("${dir}"); done
restore_network() {
  [[ "${NET_HAD_RULES}" == "0" ]] || return 0
  [[ -z "$(podman ps -q 2>/dev/null)" ]] || return 0
  # A per-network chain (NETAVARK-<hex id>) means some network is still up.
  if iptables -t nat -S 2>/dev/null | grep -E '^-N NETAVARK-[0-9A-F]{8,}' >/dev/null; then return 0; fi
  local table line chain
  for table in nat filter; do
    iptables -t "${table}" -S 2>/dev/null \
      | grep -E '^-A (PREROUTING|INPUT|OUTPUT|POSTROUTING|FORWARD) .*-j NETAVARK' \
      | while read -r line; do eval "iptables -t ${table} -D ${line#-A }"; done
    for chain in $(iptables -t "${table}" -S 2>/dev/null | awk '/^-N NETAVARK/ { print $2 }'); do
      iptables -t "${table}" -F "${chain}"
    done
    for chain in $(iptables -t "${table}" -S 2>/dev/null | awk '/^-N NETAVARK/ { print $2 }'); do
      iptables -t "${table}" -X "${chain}"
    done
  done
  echo "${NET_IP_FORWARD}" > /proc/sys/net/ipv4/ip_forward
  [[ "${NET_HAD_RUN_DIR}" == "1" ]] || rm -rf /run/containers/networks
  rmdir /run/containers "${NEW_RUN_DIRS[@]}" 2>/dev/null
  return 0
}

cleanup() {
  local rc=$?
  set +e
  if [[ -n "${STAGE_NAME}" ]]; then
    log "stage '${STAGE_NAME}' FAILED after $(( $(date +%s) - STAGE_START )) s"
    STAGE_NAME=""
    if podman container exists "${CONTAINER}" 2>/dev/null; then
      log "container log (last 40 lines):"
      podman logs --tail 40 "${CONTAINER}" 2>&1 | sed 's/^/  | /'
    fi
  fi
  log "cleanup"
  podman rm -f -t 0 "${CONTAINER}" >/dev/null 2>&1
  if [[ "${KEEP_IMAGE}" != "1" ]]; then
    podman rmi -f "${IMAGE}" >/dev/null 2>&1
  fi
  if [[ "${PURGE}" == "1" ]]; then
    podman rmi -f "${DEPS_IMAGE}" "${BASE_IMAGE}" >/dev/null 2>&1
  fi
  # kube play builds podman's pod infra image locally (no registry).
  if [[ -z "$(podman pod ps -q 2>/dev/null)" ]]; then
    podman images --format '{{.Repository}}:{{.Tag}}' | grep '^localhost/podman-pause:' \
      | xargs -r podman rmi -f >/dev/null 2>&1
  fi
  [[ "${KEEP_CACHE}" == "1" ]] || podman image prune -f >/dev/null 2>&1
  # Networks this run made (kube play's podman-default-kube-network); their
  # definitions live under ${CACHE}/networks, never /etc/containers.
  if [[ -z "$(podman ps -aq 2>/dev/null)" ]]; then
    podman network ls --format '{{.Name}}' 2>/dev/null | grep -vx podman \
      | xargs -r podman network rm -f >/dev/null 2>&1
  fi
  restore_network
  rm -rf "${TMP}"
  if [[ ${#STAGE_TIMES[@]} -gt 0 ]]; then
    log "stage times:"
    printf '  %s\n' "${STAGE_TIMES[@]}"
  fi
  if [[ ${rc} -eq 0 ]]; then
    log "all stages passed in $(( $(date +%s) - SCRIPT_START )) s"
  else
    log "FAILED (exit ${rc}) after $(( $(date +%s) - SCRIPT_START )) s"
  fi
  exit "${rc}"
}
trap cleanup EXIT

# --- 0. tools ------------------------------------------------------------------
stage "prerequisites"
need=()
for tool in podman:podman runc:runc debootstrap:debootstrap netavark:/usr/lib/podman/netavark \
            iptables:iptables conmon:conmon; do
  package="${tool%%:*}"
  probe="${tool#*:}"
  if [[ "${probe}" == /* ]]; then [[ -x "${probe}" ]] || need+=("${package}")
  else command -v "${probe}" >/dev/null 2>&1 || need+=("${package}"); fi
done
if [[ ${#need[@]} -gt 0 ]]; then
  log "installing ${need[*]} (Debian packages)"
  [[ "$(id -u)" -eq 0 ]] || fail "need root to install ${need[*]}"
  apt-get update -q >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
    "${need[@]}" aardvark-dns catatonit >/dev/null
fi
[[ -x "${CLIENT}" ]] || fail "no host vo_client at ${CLIENT} (run scripts/build.sh, or pass --client=PATH)"
[[ -f "${SEQUENCE}/times.txt" ]] || fail "no KITTI-layout sequence at ${SEQUENCE}"
log "$(podman --version), runc $(runc --version | awk 'NR == 1 {print $3}'), cache ${CACHE}"
# Leftovers of an interrupted run.
podman rm -f -t 0 "${CONTAINER}" >/dev/null 2>&1 || true

# --- 1. base image -------------------------------------------------------------
stage "base image"
if podman image exists "${BASE_IMAGE}"; then
  log "${BASE_IMAGE} already in storage"
else
  if [[ ! -s "${BASE_TARBALL}" ]]; then
    log "debootstrap --variant=minbase bookworm (about 2 min, cached afterwards)"
    rootfs="${CACHE}/rootfs.partial"
    rm -rf "${rootfs}"
    nice -n 10 debootstrap --variant=minbase bookworm "${rootfs}" http://deb.debian.org/debian \
      > "${CACHE}/debootstrap.log" 2>&1 || { tail -20 "${CACHE}/debootstrap.log"; fail "debootstrap"; }
    # Package lists are fetched again by every image build anyway.
    rm -rf "${rootfs}/var/lib/apt/lists/"* "${rootfs}/var/cache/apt/"*.bin \
      "${rootfs}/var/log/"*.log
    tar -C "${rootfs}" --numeric-owner -cf "${BASE_TARBALL}.partial" .
    mv "${BASE_TARBALL}.partial" "${BASE_TARBALL}"
    rm -rf "${rootfs}"
  else
    log "importing the cached tarball ${BASE_TARBALL}"
  fi
  podman import --change 'CMD ["/bin/bash"]' "${BASE_TARBALL}" "${BASE_IMAGE}" \
    > "${TMP}/import.log" 2>&1 || { cat "${TMP}/import.log"; fail "podman import"; }
fi
log "${BASE_IMAGE}: $(podman image inspect -f '{{.Size}}' "${BASE_IMAGE}" | awk '{printf "%.0f MB", $1/1e6}')"

# --- 2. image build ------------------------------------------------------------
BUILD_ARGS=(--network host --format docker -f "${ROOT}/deploy/Dockerfile"
            --ignorefile "${ROOT}/deploy/Dockerfile.dockerignore"
            --build-arg "BASE_IMAGE=${BASE_IMAGE}" --build-arg "JOBS=$(nproc)")
stage "build deps image"
# A tagged image is never pruned as dangling: it keeps the expensive
# apt-get layer of the build stage between runs.
nice -n 10 podman build "${BUILD_ARGS[@]}" --target build-deps -t "${DEPS_IMAGE}" "${ROOT}" \
  > "${TMP}/build-deps.log" 2>&1 || { tail -40 "${TMP}/build-deps.log"; fail "build-deps"; }
stage "image build (SKIP_TESTS=${SKIP_TESTS})"
nice -n 10 podman build "${BUILD_ARGS[@]}" --build-arg "SKIP_TESTS=${SKIP_TESTS}" -t "${IMAGE}" "${ROOT}" \
  > "${TMP}/build.log" 2>&1 || { tail -60 "${TMP}/build.log"; fail "image build"; }
grep -E "runtime-libs:|tests passed|tests failed" "${TMP}/build.log" | sed 's/^/  | /' || true

# --- 3. image checks -----------------------------------------------------------
stage "image checks"
user="$(podman image inspect -f '{{.Config.User}}' "${IMAGE}")"
[[ -n "${user}" && "${user%%:*}" != "0" && "${user%%:*}" != "root" ]] || fail "image runs as '${user}'"
podman image inspect -f '{{json .Config.ExposedPorts}}' "${IMAGE}" | grep '50051/tcp' >/dev/null \
  || fail "image does not expose 50051/tcp"
health="$(podman image inspect -f '{{json .Config.Healthcheck}}' "${IMAGE}")"
[[ "${health}" == *"vo_client"*"health"* ]] || fail "image has no vo_client HEALTHCHECK: ${health}"
[[ "$(podman image inspect -f '{{.Config.StopSignal}}' "${IMAGE}")" == *TERM* ]] || fail "STOPSIGNAL"
size_mb="$(podman image inspect -f '{{.Size}}' "${IMAGE}" | awk '{printf "%.0f", $1/1e6}')"
log "image ${IMAGE}: ${size_mb} MB (limit ${MAX_SIZE_MB}), user ${user}"
[[ "${size_mb}" -le "${MAX_SIZE_MB}" ]] || fail "image is ${size_mb} MB, over ${MAX_SIZE_MB} MB"
podman run --rm --no-healthcheck "${IMAGE}" /usr/local/bin/vo_server --version | sed 's/^/  | /'
podman run --rm --no-healthcheck "${IMAGE}" /usr/local/bin/vo_client --version | sed 's/^/  | /'

# --- 4. run --------------------------------------------------------------------
stage "container start"
# 127.0.0.1:: lets podman pick a free host port. There is no systemd here to
# run the HEALTHCHECK on a timer (podman says so on stderr; filtered): it is
# run once by hand below.
quiet_podman() { podman "$@" 2> >(grep -v 'systemd connection' >&2); }
quiet_podman run -d --name "${CONTAINER}" -p 127.0.0.1::50051 "${IMAGE}" >/dev/null
address="$(podman port "${CONTAINER}" 50051/tcp | sed -n 1p)"
[[ "${address}" == 127.0.0.1:* ]] || fail "unexpected published address '${address}'"
log "server at ${address}"
serving=0
for _ in $(seq 1 150); do
  if "${CLIENT}" health --server="${address}" --rpc_timeout_s=1 >/dev/null 2>&1; then serving=1; break; fi
  [[ "$(podman inspect -f '{{.State.Running}}' "${CONTAINER}")" == "true" ]] || fail "container exited"
  sleep 0.2
done
[[ ${serving} -eq 1 ]] || fail "vo_client health never returned SERVING"
[[ "$("${CLIENT}" health --server="${address}")" == "SERVING" ]] || fail "health output"
# The image's own HEALTHCHECK, run inside the container as podman would.
podman healthcheck run "${CONTAINER}" > "${TMP}/healthcheck.out" 2>&1 \
  || { cat "${TMP}/healthcheck.out"; fail "podman healthcheck run"; }
status="$(podman inspect -f '{{.State.Health.Status}}' "${CONTAINER}")"
[[ "${status}" == "healthy" ]] || fail "HEALTHCHECK status '${status}'"
log "health: SERVING from the host; the image's HEALTHCHECK says ${status}"

# --- 5. stream vs in-process run ---------------------------------------------
stage "stream vs run"
lengths="--lengths=5,10,15,20"
"${CLIENT}" run --sequence="${SEQUENCE}" --output="${TMP}/run.txt" "${lengths}" --json \
  > "${TMP}/run.json" 2> "${TMP}/run.err" || { cat "${TMP}/run.err"; fail "vo_client run"; }
"${CLIENT}" stream --server="${address}" --sequence="${SEQUENCE}" --output="${TMP}/stream.txt" \
  "${lengths}" --json > "${TMP}/stream.json" 2> "${TMP}/stream.err" \
  || { cat "${TMP}/stream.err"; fail "vo_client stream"; }
frames="$(wc -l < "${SEQUENCE}/times.txt")"
field() { tail -1 "$1" | grep -o "\"$2\": [^,}]*" | sed -n 1p | sed 's/.*: //'; }
[[ "$(field "${TMP}/run.json" frames)" == "${frames}" ]] || fail "run tracked $(field "${TMP}/run.json" frames) of ${frames} frames"
[[ "$(field "${TMP}/stream.json" frames)" == "${frames}" ]] || fail "stream answered $(field "${TMP}/stream.json" frames) of ${frames} frames"
[[ "$(wc -l < "${TMP}/stream.txt")" -eq "${frames}" ]] || fail "stream pose file has $(wc -l < "${TMP}/stream.txt") lines"
cmp "${TMP}/run.txt" "${TMP}/stream.txt" || fail "poses from the container differ from the in-process run"
score_keys=(lost_frames)
[[ -f "${SEQUENCE}/poses.txt" ]] && score_keys+=(segments t_err_pct r_err_deg_per_m ate_rmse_m final_err_m)
for key in "${score_keys[@]}"; do
  a="$(field "${TMP}/run.json" "${key}")"; b="$(field "${TMP}/stream.json" "${key}")"
  [[ -n "${a}" && "${a}" == "${b}" ]] || fail "${key}: run ${a:-missing}, stream ${b:-missing}"
done
log "${frames} frames: poses identical byte for byte; t_err_pct $(field "${TMP}/run.json" t_err_pct)," \
    "stream $(field "${TMP}/stream.json" fps) fps, p50 $(field "${TMP}/stream.json" latency_p50_ms) ms"

# --- 6. SIGTERM ----------------------------------------------------------------
stage "SIGTERM"
quiet_podman kill --signal TERM "${CONTAINER}" >/dev/null
code="$(timeout 60 podman wait "${CONTAINER}")" || fail "container still running 60 s after SIGTERM"
[[ "${code}" == "0" ]] || { podman logs --tail 20 "${CONTAINER}" 2>&1 | sed 's/^/  | /'; fail "exit code ${code} after SIGTERM"; }
# grep without -q: under pipefail, grep -q exiting at the first match can kill
# podman logs with SIGPIPE while it still writes, failing the check at random.
podman logs "${CONTAINER}" 2>&1 | grep "SIGTERM" >/dev/null || fail "server log does not mention SIGTERM"
log "exit code 0 after SIGTERM"
quiet_podman rm -f "${CONTAINER}" >/dev/null

# --- 7. Kubernetes manifests under podman kube play -------------------------
if [[ "${KUBE_PLAY}" == "1" ]]; then
  stage "kube play"
  "${ROOT}/scripts/k8s-check.sh" --play="${IMAGE}" --client="${CLIENT}"
fi
stage_end

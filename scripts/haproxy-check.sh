#!/usr/bin/env bash
# `haproxy -c` of the shipped HAProxy configs, with the environment they read
# set to example addresses: deploy/haproxy/haproxy.cfg (static replicas) and
# deploy/k8s/lb/haproxy.cfg (DNS discovery, peers). CTest deploy/haproxy_config.
# Exit 77 (CTest: skipped) when haproxy is missing, unless CI is set.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
HAPROXY="$(command -v haproxy || echo /usr/sbin/haproxy)"
if [[ ! -x "${HAPROXY}" ]]; then
  echo "haproxy-check: no haproxy (apt-get install -y haproxy)" >&2
  [[ -n "${CI:-}" ]] && exit 1
  exit 77
fi
VO_LB_BIND=127.0.0.1:50050 VO_LB_STATS=127.0.0.1:8404 \
  VO_REPLICA_1=127.0.0.1:50051 VO_REPLICA_2=127.0.0.1:50052 VO_REPLICA_3=127.0.0.1:50053 \
  "${HAPROXY}" -c -f "${ROOT}/deploy/haproxy/haproxy.cfg"
VO_LB_PEER_0_NAME=vo-lb-0 VO_LB_PEER_1_NAME=vo-lb-1 \
  VO_LB_PEER_0=127.0.0.1:10000 VO_LB_PEER_1=127.0.0.1:10001 VO_SERVER_DNS=localhost:50051 \
  "${HAPROXY}" -c -L vo-lb-0 -f "${ROOT}/deploy/k8s/lb/haproxy.cfg"

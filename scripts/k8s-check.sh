#!/usr/bin/env bash
# Checks the Kubernetes manifests in deploy/k8s/ without a cluster.
#
# Offline, always:
#   1. render: `kubectl kustomize deploy/k8s` (the service) plus
#      batch-job.yaml (applied on its own);
#   2. schema: every object validated against the Kubernetes 1.27 OpenAPI
#      schemas (the npm package kubernetes-models, installed once into the
#      cache folder; needs the npm registry the first time);
#   3. consistency, which no schema sees (Python + PyYAML): selectors match
#      the pod labels, named ports and probe ports exist and agree with
#      --listen, the HPA targets the Deployment and has CPU requests to work
#      with, the grace period covers preStop + --shutdown_grace_s, the pods
#      run as the image's non-root user, the Job is Indexed, ...
#   `kubectl create --dry-run=client` is not used: even client-side dry runs
#   need an API server for discovery (the REST mapping of each kind), and
#   none runs here.
#
# With --play=IMAGE (scripts/container-test.sh passes its freshly built image
# and podman configuration), also for real, on 127.0.0.1:
#   4. `podman kube play` of the rendered Deployment (one replica, the gRPC
#      port published on a free loopback port), then `vo_client stream` of a
#      sequence against it, poses byte-identical to the in-process run;
#   5. the batch Job's pod template as a Pod with JOB_COMPLETION_INDEX=0
#      and host folders for its two volumes, on a synthetic sequence: exit 0
#      and a pose file identical to `vo_client run` on the host.
#
# Usage: scripts/k8s-check.sh [--play=IMAGE] [--client=PATH] [--cache=DIR]
#          [--sequence=DIR]
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
K8S="${ROOT}/deploy/k8s"
START="$(date +%s)"
log() { echo "[$(date '+%Y-%m-%d %H:%M:%S')] k8s-check: $*"; }
fail() { log "FAILED: $*"; exit 1; }

PLAY_IMAGE=""
CLIENT="${ROOT}/build/bin/vo_client"
CACHE="${VO_CONTAINER_CACHE:-${ROOT}/build/container-cache}"
SEQUENCE="${ROOT}/tests/data/kitti00_sample"
for arg in "$@"; do
  case "${arg}" in
    --play=*) PLAY_IMAGE="${arg#*=}" ;;
    --client=*) CLIENT="${arg#*=}" ;;
    --cache=*) CACHE="${arg#*=}" ;;
    --sequence=*) SEQUENCE="${arg#*=}" ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "k8s-check: unknown argument '${arg}' (see --help)" >&2; exit 2 ;;
  esac
done
mkdir -p "${CACHE}"
CACHE="$(cd "${CACHE}" && pwd)"
TMP="$(mktemp -d "${TMPDIR:-/tmp}/stereo-vo-k8s-check.XXXXXX")"
PLAYED=()
cleanup() {
  local rc=$?
  set +e
  for file in "${PLAYED[@]}"; do podman kube down "${file}" >/dev/null 2>&1; done
  rm -rf "${TMP}"
  if [[ ${rc} -eq 0 ]]; then log "passed in $(( $(date +%s) - START )) s"
  else log "FAILED (exit ${rc}) after $(( $(date +%s) - START )) s"; fi
  exit "${rc}"
}
trap cleanup EXIT

PYTHON=/usr/bin/python3
if ! "${PYTHON}" -c 'import yaml' 2>/dev/null; then
  log "installing python3-yaml (Debian)"
  apt-get install -y -q --no-install-recommends python3-yaml >/dev/null
fi

# --- 1. render ----------------------------------------------------------------
if command -v kubectl >/dev/null 2>&1 && kubectl kustomize --help >/dev/null 2>&1; then
  log "render: $(kubectl version --client 2>/dev/null | sed -n 1p)"
  kubectl kustomize "${K8S}" > "${TMP}/service.yaml"
else
  # Debian's kubernetes-client (1.20) bundles a kustomize too old for the
  # `labels:` field; without kubectl the resources are checked unrendered.
  log "render: no kubectl; checking the kustomization's resources as written"
  "${PYTHON}" - "${K8S}" > "${TMP}/service.yaml" <<'EOF'
import sys, yaml, pathlib
k8s = pathlib.Path(sys.argv[1])
kustomization = yaml.safe_load((k8s / "kustomization.yaml").read_text())
docs = []
for resource in kustomization["resources"]:
    docs.extend(d for d in yaml.safe_load_all((k8s / resource).read_text()) if d)
print(yaml.safe_dump_all(docs))
EOF
fi
cat "${TMP}/service.yaml" > "${TMP}/all.yaml"
echo "---" >> "${TMP}/all.yaml"
cat "${K8S}/batch-job.yaml" >> "${TMP}/all.yaml"
# HAProxy in front (deploy/k8s/lb): its own kustomization, its resources as
# written (the ConfigMap is generated from haproxy.cfg, which
# scripts/haproxy-check.sh checks with haproxy -c).
echo "---" >> "${TMP}/all.yaml"
cat "${K8S}/lb/haproxy.yaml" >> "${TMP}/all.yaml"
log "render: $(grep -c '^kind:' "${TMP}/all.yaml") objects"

# --- 2. schema ----------------------------------------------------------------
MODELS="${CACHE}/k8s-models"
if [[ ! -f "${MODELS}/node_modules/kubernetes-models/package.json" ||
      ! -f "${MODELS}/node_modules/js-yaml/package.json" ]]; then
  log "schema: npm install kubernetes-models (Kubernetes 1.27 schemas), once"
  mkdir -p "${MODELS}"
  (cd "${MODELS}" && timeout 300 npm install --no-audit --no-fund --silent --prefix "${MODELS}" \
    kubernetes-models@5.1.0 js-yaml@4.1.0 >/dev/null) \
    || log "schema: WARNING: npm install failed (no npm registry?); schema validation skipped"
fi
cat > "${MODELS}/validate.mjs" <<'EOF'
// Validates every object of a multi-document YAML file against the
// Kubernetes OpenAPI schema of its apiVersion/kind (kubernetes-models).
import { readFileSync } from "node:fs";
import yaml from "js-yaml";

const groupPath = (apiVersion) =>
  apiVersion.includes("/") ? apiVersion : `v1`;  // "apps/v1" -> apps/v1, "v1" -> v1
let failures = 0;
for (const object of yaml.loadAll(readFileSync(process.argv[2], "utf8"))) {
  if (!object) continue;
  const what = `${object.kind}/${object.metadata?.name}`;
  let Model;
  try {
    const module = await import(`kubernetes-models/${groupPath(object.apiVersion)}/${object.kind}`);
    Model = module[object.kind];
  } catch (error) {
    console.log(`  ${what}: no schema for ${object.apiVersion} ${object.kind}`);
    failures++;
    continue;
  }
  try {
    new Model(object).validate();
    console.log(`  ${what}: valid ${object.apiVersion}`);
  } catch (error) {
    console.log(`  ${what}: INVALID: ${error.message}`);
    failures++;
  }
}
process.exit(failures === 0 ? 0 : 1);
EOF
if [[ -f "${MODELS}/node_modules/kubernetes-models/package.json" ]] && command -v node >/dev/null; then
  log "schema:"
  NODE_PATH="${MODELS}/node_modules" node "${MODELS}/validate.mjs" "${TMP}/all.yaml" \
    || fail "schema validation"
fi

# --- 3. consistency -------------------------------------------------------------
log "consistency:"
"${PYTHON}" - "${TMP}/all.yaml" "${ROOT}/deploy/Dockerfile" "${K8S}/lb/haproxy.cfg" <<'EOF'
import re, sys, yaml

docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
dockerfile = open(sys.argv[2]).read()
by_kind = {}
for d in docs:
    by_kind.setdefault(d["kind"], []).append(d)
errors = []
def check(ok, message):
    print(f"  {'ok  ' if ok else 'FAIL'} {message}")
    if not ok:
        errors.append(message)
def is_lb(d):
    return d["metadata"].get("labels", {}).get("app.kubernetes.io/name") == "vo-lb"
def one(kind):
    items = [d for d in by_kind.get(kind, []) if not is_lb(d)]
    check(len(items) == 1, f"exactly one {kind} (found {len(items)})")
    return items[0] if items else {}
def flag(args, name):
    for a in args:
        if a.startswith(f"--{name}="):
            return a.split("=", 1)[1]
    return None
def matches(selector, labels):
    return all(labels.get(k) == v for k, v in (selector or {}).items())

image_user = re.search(r"^USER\s+(\d+)", dockerfile, re.M)
image_user = int(image_user.group(1)) if image_user else None

deployment, service, hpa, pdb, job = (one(k) for k in
    ("Deployment", "Service", "HorizontalPodAutoscaler", "PodDisruptionBudget", "Job"))
pod = deployment["spec"]["template"]
pod_labels = pod["metadata"]["labels"]
spec = pod["spec"]
container = spec["containers"][0]
args = container.get("command", []) + container.get("args", [])
ports = {p["name"]: p["containerPort"] for p in container.get("ports", [])}

check(matches(deployment["spec"]["selector"]["matchLabels"], pod_labels),
      "Deployment selector matches its pod labels")
listen = flag(args, "listen") or ""
check(listen.endswith(f":{ports.get('grpc')}") and listen.startswith("0.0.0.0:"),
      f"--listen={listen} serves the grpc containerPort {ports.get('grpc')} on all interfaces")
metrics = flag(args, "metrics_listen") or ""
check(metrics.endswith(f":{ports.get('metrics')}"),
      f"--metrics_listen={metrics} matches the metrics containerPort")
annotations = pod["metadata"].get("annotations", {})
check(str(annotations.get("prometheus.io/port")) == str(ports.get("metrics")),
      "prometheus.io/port annotation is the metrics port")
for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
    p = container.get(probe, {})
    check(p.get("grpc", {}).get("port") == ports.get("grpc"),
          f"{probe} is a gRPC health probe on the grpc port")
check(container.get("readinessProbe", {}).get("failureThreshold", 3) == 1,
      "readiness drops on the first NOT_SERVING (drain takes the pod out at once)")
grace = float(flag(args, "shutdown_grace_s") or 10)
pre_stop = container.get("lifecycle", {}).get("preStop", {}).get("exec", {}).get("command", [])
pre_stop_s = float(pre_stop[-1]) if pre_stop and pre_stop[0].endswith("sleep") else 0.0
termination = spec.get("terminationGracePeriodSeconds", 30)
check(termination >= pre_stop_s + grace + 1,
      f"terminationGracePeriodSeconds {termination} >= preStop {pre_stop_s:g} + "
      f"--shutdown_grace_s {grace:g} + 1")
resources = container.get("resources", {})
check("cpu" in resources.get("requests", {}), "CPU request set (the HPA scales on utilisation of it)")
check("memory" in resources.get("requests", {}) and "memory" in resources.get("limits", {}),
      "memory request and limit set")
def mib(q):
    units = {"Ki": 1 / 1024, "Mi": 1, "Gi": 1024}
    for unit, factor in units.items():
        if str(q).endswith(unit):
            return float(str(q)[:-2]) * factor
    return float(q) / 2**20
check(mib(resources["limits"]["memory"]) >= mib(resources["requests"]["memory"]),
      "memory limit >= request")
security = spec.get("securityContext", {})
check(security.get("runAsNonRoot") is True and security.get("runAsUser") == image_user,
      f"pods run as non-root uid {security.get('runAsUser')} (the image's USER {image_user})")
strategy = deployment["spec"].get("strategy", {}).get("rollingUpdate", {})
check(strategy.get("maxUnavailable") == 0, "rollouts never drop below the wanted replicas")

check(service["spec"].get("clusterIP") == "None", "Service is headless")
check(matches(service["spec"]["selector"], pod_labels), "Service selector matches the pods")
for port in service["spec"]["ports"]:
    target = port.get("targetPort")
    check(target in ports or target in ports.values(),
          f"Service port {port['name']} targets an existing container port ({target})")

target = hpa["spec"]["scaleTargetRef"]
check(target["kind"] == "Deployment" and target["name"] == deployment["metadata"]["name"],
      "HPA targets the Deployment")
check(any(m.get("resource", {}).get("name") == "cpu" for m in hpa["spec"]["metrics"]),
      "HPA scales on CPU")
check(hpa["spec"]["minReplicas"] >= 2, "HPA keeps at least 2 replicas (the PDB can then allow 1 down)")
check(matches(pdb["spec"]["selector"]["matchLabels"], pod_labels), "PDB selects the pods")
check(("maxUnavailable" in pdb["spec"]) != ("minAvailable" in pdb["spec"]),
      "PDB sets exactly one of maxUnavailable / minAvailable")

jspec = job["spec"]
check(jspec.get("completionMode") == "Indexed", "batch Job is Indexed")
check(1 <= jspec.get("parallelism", 1) <= jspec["completions"], "1 <= parallelism <= completions")
jpod = jspec["template"]["spec"]
check(jpod.get("restartPolicy") in ("Never", "OnFailure"), "Job pods restart Never/OnFailure")
check(jpod.get("securityContext", {}).get("runAsUser") == image_user, "Job pods run as the image's user")
jcontainer = jpod["containers"][0]
volumes = {v["name"] for v in jpod.get("volumes", [])}
mounts = {m["name"]: m["mountPath"] for m in jcontainer.get("volumeMounts", [])}
check(set(mounts) <= volumes, "every Job volumeMount has a volume")
env = {e["name"]: e.get("value") for e in jcontainer.get("env", [])}
check(env.get("VO_SEQUENCES") in mounts.values() and env.get("VO_POSES") in mounts.values(),
      "VO_SEQUENCES and VO_POSES are mounted volumes")
script = " ".join(jcontainer.get("args", []))
check("JOB_COMPLETION_INDEX" in script, "the Job script uses JOB_COMPLETION_INDEX")
# HAProxy (deploy/k8s/lb): in front of the headless Service, two proxies
# that find each other as peers.
lb_set = next((d for d in docs if d["kind"] == "StatefulSet" and is_lb(d)), {})
lb_services = {d["metadata"]["name"]: d for d in docs if d["kind"] == "Service" and is_lb(d)}
check(lb_set.get("spec", {}).get("replicas") == 2, "two HAProxy replicas (StatefulSet vo-lb)")
lb_pod = lb_set.get("spec", {}).get("template", {})
lb_container = lb_pod.get("spec", {}).get("containers", [{}])[0]
lb_ports = {p["name"]: p["containerPort"] for p in lb_container.get("ports", [])}
check(matches(lb_set.get("spec", {}).get("selector", {}).get("matchLabels"),
              lb_pod.get("metadata", {}).get("labels", {})), "vo-lb selector matches its pods")
peers = lb_services.get(lb_set.get("spec", {}).get("serviceName"), {})
check(peers.get("spec", {}).get("clusterIP") == "None" and
      peers.get("spec", {}).get("publishNotReadyAddresses") is True,
      "the peers Service is headless and publishes pods before they are ready")
front = lb_services.get("vo-lb", {})
check(front.get("spec", {}).get("clusterIP") != "None" and
      all(p.get("targetPort") in lb_ports for p in front.get("spec", {}).get("ports", [])),
      "Service vo-lb is a ClusterIP on the proxies' named ports")
lb_script = " ".join(lb_container.get("args", []))
lb_cfg = open(sys.argv[3]).read()
check(f"{service['metadata']['name']}." in lb_script and "server-template" in lb_cfg and
      "resolvers" in lb_cfg, "HAProxy discovers the vo_server pods by DNS of the headless Service")
check("stick store-response res.hdr(x-vo-session)" in lb_cfg and "peers vo_lb" in lb_cfg,
      "the stick table learns x-vo-session and is shared through peers")
check(f":{lb_ports.get('grpc')} proto h2" in lb_cfg and
      f":{ports.get('grpc')}" in lb_script, "h2 on both sides, on the grpc ports")
for d in docs:
    for c in d.get("spec", {}).get("template", {}).get("spec", {}).get("containers", []):
        check(c.get("securityContext", {}).get("readOnlyRootFilesystem") is True,
              f"{d['kind']} container {c['name']} has a read-only root filesystem")
if errors:
    print(f"  {len(errors)} check(s) failed")
    sys.exit(1)
EOF

# --- 4./5. podman kube play -----------------------------------------------------
if [[ -z "${PLAY_IMAGE}" ]]; then
  log "no --play=IMAGE: skipped podman kube play (scripts/container-test.sh runs it)"
  exit 0
fi
command -v podman >/dev/null || fail "--play needs podman"
podman image exists "${PLAY_IMAGE}" || fail "no image ${PLAY_IMAGE} in podman storage"
[[ -x "${CLIENT}" ]] || fail "no host vo_client at ${CLIENT}"

free_port() {
  "${PYTHON}" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

log "kube play: Deployment"
port="$(free_port)"
"${PYTHON}" - "${TMP}/service.yaml" "${PLAY_IMAGE}" "${port}" > "${TMP}/play-deployment.yaml" <<'EOF'
import sys, yaml
docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
deployment = next(d for d in docs if d["kind"] == "Deployment")
deployment["spec"]["replicas"] = 1
container = deployment["spec"]["template"]["spec"]["containers"][0]
container["image"] = sys.argv[2]
container["imagePullPolicy"] = "Never"
# podman kube play has no status.podIP in the downward API: the one pod here
# advertises the loopback address it is published on.
for e in container.get("env", []):
    if e.get("valueFrom", {}).get("fieldRef", {}).get("fieldPath") == "status.podIP":
        del e["valueFrom"]
        e["value"] = "127.0.0.1"
for p in container["ports"]:
    if p["name"] == "grpc":
        p["hostPort"] = int(sys.argv[3])
        p["hostIP"] = "127.0.0.1"
print(yaml.safe_dump(deployment))
EOF
podman kube play "${TMP}/play-deployment.yaml" > "${TMP}/play-deployment.out" 2>&1 \
  || { cat "${TMP}/play-deployment.out"; fail "podman kube play of the Deployment"; }
PLAYED+=("${TMP}/play-deployment.yaml")
address="127.0.0.1:${port}"
serving=0
for _ in $(seq 1 150); do
  if "${CLIENT}" health --server="${address}" --rpc_timeout_s=1 >/dev/null 2>&1; then serving=1; break; fi
  sleep 0.2
done
[[ ${serving} -eq 1 ]] || { podman pod logs --tail 20 vo-server-pod 2>&1 || true; fail "the Deployment's pod never became SERVING"; }
"${CLIENT}" run --sequence="${SEQUENCE}" --output="${TMP}/run.txt" --json > "${TMP}/run.json" 2>/dev/null \
  || fail "vo_client run"
"${CLIENT}" stream --server="${address}" --sequence="${SEQUENCE}" --output="${TMP}/stream.txt" \
  --json > "${TMP}/stream.json" 2> "${TMP}/stream.err" || { cat "${TMP}/stream.err"; fail "vo_client stream"; }
frames="$(wc -l < "${SEQUENCE}/times.txt")"
[[ "$(wc -l < "${TMP}/stream.txt")" -eq "${frames}" ]] || fail "stream wrote $(wc -l < "${TMP}/stream.txt") of ${frames} poses"
cmp "${TMP}/run.txt" "${TMP}/stream.txt" || fail "poses from the kube-played Deployment differ from run"
log "kube play: Deployment at ${address}: ${frames} frames streamed, poses identical to run"
podman kube down "${TMP}/play-deployment.yaml" >/dev/null
PLAYED=()

log "kube play: batch Job pod spec (index 0, synthetic sequence)"
mkdir -p "${TMP}/batch/sequences" "${TMP}/batch/poses"
"${CLIENT}" synth --output="${TMP}/batch/sequences/synth_a" --frames=8 --seed=3 >/dev/null 2>&1 \
  || fail "vo_client synth"
"${CLIENT}" synth --output="${TMP}/batch/sequences/synth_b" --frames=8 --seed=4 >/dev/null 2>&1 \
  || fail "vo_client synth"
# The pod runs as uid 10001; the host folder must be writable for it.
chmod -R a+rX "${TMP}/batch/sequences"
chmod 0777 "${TMP}/batch/poses"
"${PYTHON}" - "${K8S}/batch-job.yaml" "${PLAY_IMAGE}" "${TMP}/batch" > "${TMP}/play-batch.yaml" <<'EOF'
import sys, yaml
job = yaml.safe_load(open(sys.argv[1]))
template = job["spec"]["template"]
pod = {"apiVersion": "v1", "kind": "Pod",
       "metadata": {"name": "vo-batch-0", "labels": template["metadata"]["labels"]},
       "spec": template["spec"]}
container = pod["spec"]["containers"][0]
container["image"] = sys.argv[2]
container["imagePullPolicy"] = "Never"
# What the Job controller would add for completion index 0.
container["env"].append({"name": "JOB_COMPLETION_INDEX", "value": "0"})
for volume in pod["spec"]["volumes"]:
    volume.pop("persistentVolumeClaim")
    volume["hostPath"] = {"path": f"{sys.argv[3]}/{volume['name']}", "type": "Directory"}
print(yaml.safe_dump(pod))
EOF
podman kube play "${TMP}/play-batch.yaml" > "${TMP}/play-batch.out" 2>&1 \
  || { cat "${TMP}/play-batch.out"; fail "podman kube play of the batch pod"; }
PLAYED+=("${TMP}/play-batch.yaml")
code="$(timeout 120 podman wait vo-batch-0-vo-batch)" || fail "batch pod did not finish in 120 s"
podman logs vo-batch-0-vo-batch 2>&1 | grep 'vo-batch:' | sed 's/^/  | /' || true
[[ "${code}" == "0" ]] || { podman logs --tail 20 vo-batch-0-vo-batch 2>&1; fail "batch pod exited ${code}"; }
[[ -f "${TMP}/batch/poses/synth_a.txt" ]] || fail "batch pod wrote no poses/synth_a.txt"
[[ ! -e "${TMP}/batch/poses/synth_b.txt" ]] || fail "index 0 also processed synth_b"
"${CLIENT}" run --sequence="${TMP}/batch/sequences/synth_a" --num_threads=1 \
  --output="${TMP}/batch/run_a.txt" >/dev/null 2>&1 || fail "vo_client run on synth_a"
cmp "${TMP}/batch/run_a.txt" "${TMP}/batch/poses/synth_a.txt" \
  || fail "the batch pod's poses differ from the host's vo_client run"
log "kube play: batch pod index 0 processed synth_a (8 frames), poses identical to run"

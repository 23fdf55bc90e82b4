# HAProxy in front of vo_server (deploy/k8s): `kubectl apply -k deploy/k8s/lb`.
# Checked offline by scripts/k8s-check.sh; the config by CTest
# (deploy/haproxy_config: haproxy -c).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - haproxy.yaml
configMapGenerator:
  - name: vo-lb-config
    files:
      - haproxy.cfg
labels:
  - pairs:
      app.kubernetes.io/part-of: stereo-vo
    includeSelectors: false

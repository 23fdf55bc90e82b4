# The vo_server service on Kubernetes: `kubectl apply -k deploy/k8s`.
# The batch Job (batch-job.yaml) is not listed: it is started per batch
# with `kubectl create -f deploy/k8s/batch-job.yaml`, not kept applied.
# Checked offline by scripts/k8s-check.sh.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
labels:
  - pairs:
      app.kubernetes.io/part-of: stereo-vo
    includeSelectors: false
# No registry is reachable from the build machines: push the image built by
# deploy/Dockerfile to yours and point this at it.
images:
  - name: stereo-vo
    newName: localhost/stereo-vo
    newTag: "0.1.0"

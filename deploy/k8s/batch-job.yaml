# Batch scale-out on Kubernetes: one sequence per completion index.
#
#   kubectl create -f deploy/k8s/batch-job.yaml
#
# Pod i processes the i-th sequence (sorted by folder name) of the volume
# mounted at /data/sequences (KITTI layout: one folder per sequence holding
# times.txt, calib.txt, image_0/, image_1/) and writes
# /data/poses/<folder name>.txt and <folder name>.json (the --json summary).
# Set completions to the number of sequences; an index past the last
# sequence exits 0 without work. A retried pod (node lost, OOM) starts its
# sequence again; the pose file is written through a temporary name and
# renamed, so it is complete or absent, never half written.
#
# In process by default (`vo_client run`: nothing else to scale). Set
# VO_SERVER to stream to the vo-server Service instead
# (`vo_client stream`), e.g. to use servers with more CPU than batch nodes.
#
# The two claims are not part of this file (storage classes differ per
# cluster): vo-sequences (ReadOnlyMany) and vo-poses (ReadWriteMany).
apiVersion: batch/v1
kind: Job
metadata:
  name: vo-batch
  labels:
    app.kubernetes.io/name: vo-batch
    app.kubernetes.io/part-of: stereo-vo
spec:
  completionMode: Indexed
  completions: 6
  parallelism: 3
  # Retries over the whole Job; a pod that fails twice in a row for the
  # same sequence usually means bad input, see the pod log.
  backoffLimit: 6
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vo-batch
        app.kubernetes.io/part-of: stereo-vo
    spec:
      restartPolicy: Never
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: vo-batch
          image: localhost/stereo-vo:0.1.0
          imagePullPolicy: IfNotPresent
          env:
            # Empty: run in process. HOST:PORT: stream to that server, e.g.
            # dns:///vo-server.default.svc.cluster.local:50051
            - name: VO_SERVER
              value: ""
            - name: VO_SEQUENCES
              value: /data/sequences
            - name: VO_POSES
              value: /data/poses
          command: ["/bin/bash", "-c"]
          args:
            - |
              set -euo pipefail
              index="${JOB_COMPLETION_INDEX:?set by the Indexed Job}"
              mapfile -t sequences < <(find "${VO_SEQUENCES}" -mindepth 2 -maxdepth 2 \
                -name times.txt -printf '%h\n' | sort)
              echo "vo-batch: index ${index} of ${#sequences[@]} sequences in ${VO_SEQUENCES}"
              if (( index >= ${#sequences[@]} )); then
                echo "vo-batch: no sequence for index ${index}; nothing to do"
                exit 0
              fi
              sequence="${sequences[index]}"
              name="$(basename "${sequence}")"
              partial="${VO_POSES}/.${name}.partial"
              if [[ -n "${VO_SERVER}" ]]; then
                set -- stream --server="${VO_SERVER}"
              else
                set -- run --num_threads=1
              fi
              /usr/local/bin/vo_client "$@" --sequence="${sequence}" \
                --output="${partial}.txt" --json > "${partial}.json"
              mv "${partial}.json" "${VO_POSES}/${name}.json"
              mv "${partial}.txt" "${VO_POSES}/${name}.txt"
              echo "vo-batch: wrote ${VO_POSES}/${name}.txt: $(tail -1 "${VO_POSES}/${name}.json")"
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
            limits:
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: sequences
              mountPath: /data/sequences
              readOnly: true
            - name: poses
              mountPath: /data/poses
      volumes:
        - name: sequences
          persistentVolumeClaim:
            claimName: vo-sequences
            readOnly: true
        - name: poses
          persistentVolumeClaim:
            claimName: vo-poses

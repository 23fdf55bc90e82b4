# HAProxy in front of the vo_server pods: `kubectl apply -k deploy/k8s/lb`.
# Clients connect to Service vo-lb:50051 (plain h2c inside the cluster);
# HAProxy finds the pods through the headless Service vo-server (DNS, see
# haproxy.cfg) and keeps each session on the pod that created it.
#
# A StatefulSet rather than a Deployment: the two proxies share their stick
# table as HAProxy peers, and a peers section names each peer and its
# address when HAProxy starts. Stable pod names (vo-lb-0, vo-lb-1) behind
# the headless Service vo-lb-peers give exactly that; a Deployment's random
# pod names would leave a restarted proxy out of the table.
apiVersion: v1
kind: Service
metadata:
  name: vo-lb
  labels:
    app.kubernetes.io/name: vo-lb
spec:
  selector:
    app.kubernetes.io/name: vo-lb
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
---
# Peer addresses only: published before the pods are ready, since each
# proxy resolves the other while starting.
apiVersion: v1
kind: Service
metadata:
  name: vo-lb-peers
  labels:
    app.kubernetes.io/name: vo-lb
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: vo-lb
  ports:
    - name: peers
      port: 10000
      targetPort: peers
      protocol: TCP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: vo-lb
  labels:
    app.kubernetes.io/name: vo-lb
spec:
  replicas: 2
  serviceName: vo-lb-peers
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      app.kubernetes.io/name: vo-lb
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vo-lb
    spec:
      terminationGracePeriodSeconds: 30
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 99
        runAsGroup: 99
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: haproxy
          image: haproxy:2.6
          command: ["/bin/sh", "-c"]
          # Peer addresses are resolved here: HAProxy reads a peer's address
          # once, at start, and refuses a name that does not resolve yet.
          # The other proxy gets 30 s to appear; without it this one serves
          # alone and syncs once the other connects to it.
          args:
            - |
              ns="$(cat /var/run/secrets/kubernetes.io/serviceaccount/namespace 2>/dev/null || echo default)"
              resolve() {
                for i in $(seq 30); do
                  ip="$(getent hosts "$1.vo-lb-peers.${ns}.svc.cluster.local" | cut -d' ' -f1)"
                  [ -n "${ip}" ] && { echo "${ip}:10000"; return; }
                  sleep 1
                done
                echo "127.0.0.1:1"
              }
              export VO_LB_PEER_0_NAME=vo-lb-0 VO_LB_PEER_1_NAME=vo-lb-1
              export VO_LB_PEER_0="$(resolve vo-lb-0)" VO_LB_PEER_1="$(resolve vo-lb-1)"
              export VO_SERVER_DNS="vo-server.${ns}.svc.cluster.local:50051"
              exec haproxy -W -db -L "$(hostname)" -f /usr/local/etc/haproxy/haproxy.cfg
          ports:
            - name: grpc
              containerPort: 50051
            - name: peers
              containerPort: 10000
            - name: stats
              containerPort: 8404
          readinessProbe:
            httpGet:
              path: /healthz
              port: stats
            periodSeconds: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: stats
            periodSeconds: 10
          resources:
            requests:
              cpu: 250m
              memory: 64Mi
            limits:
              memory: 256Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /usr/local/etc/haproxy
              readOnly: true
            - name: run
              mountPath: /var/run
      volumes:
        - name: config
          configMap:
            name: vo-lb-config
        - name: run
          emptyDir: {}

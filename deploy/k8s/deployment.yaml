# vo_server replicas. Sessions live in one process's memory: a Track stream
# pins its session to the pod that created it, and a pod that goes away
# loses its sessions (clients such as `vo_client batch` start the sequence
# again elsewhere). Hence: drain slowly (terminationGracePeriodSeconds covers
# preStop + --shutdown_grace_s), never scale down eagerly (hpa.yaml), and keep
# one pod through voluntary disruptions (pdb.yaml).
#
# Session affinity: each pod advertises its pod IP (--advertise_address,
# from the downward API), so the session ids it creates carry its tag
# ("<8 hex>-<32 hex>", the first 8 hex digits of SHA-256("IP:50051")). Clients
# send the id in request metadata x-vo-session (a proxy can hash on it), and
# a pod asked about a session of a pod it knows answers UNAVAILABLE with the
# owner's address in trailing metadata x-vo-owner; vo_client reconnects
# there by itself. A pod learns the other pods' addresses only from the
# static --peer_addresses list: pod IPs are not known when this manifest is
# written, so here it is unset and a pod answers another pod's session with
# NOT_FOUND ("unknown replica tag"). Clients should reach the pods through
# the headless Service (service.yaml: DNS returns every ready pod IP), which
# are the peers; turning that DNS answer (or the Endpoints API) into a live
# peer list is peer discovery, and out of scope. With stable addresses (a
# StatefulSet's pod DNS names as --advertise_address) a static
# --peer_addresses list works as is.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vo-server
  labels:
    app.kubernetes.io/name: vo-server
    app.kubernetes.io/component: server
spec:
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: vo-server
  strategy:
    type: RollingUpdate
    rollingUpdate:
      # Add the new pod first: capacity never drops during a rollout.
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vo-server
        app.kubernetes.io/component: server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # preStop (5 s) + --shutdown_grace_s (20 s) + 5 s for the process to
      # exit after the workers finish.
      terminationGracePeriodSeconds: 30
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: vo-server
      containers:
        - name: vo-server
          image: stereo-vo
          imagePullPolicy: IfNotPresent
          command: ["/usr/local/bin/vo_server"]
          env:
            - name: POD_IP
              valueFrom:
                fieldRef:
                  fieldPath: status.podIP
          args:
            - --listen=0.0.0.0:50051
            # The address other pods and clients reach this pod at; its tag
            # goes into every session id this pod creates.
            - --advertise_address=$(POD_IP):50051
            - --metrics_listen=0.0.0.0:9464
            # One worker per requested core; one engine thread per session
            # scales best with many sessions.
            - --workers=2
            - --engine_threads=1
            # Sized with the memory limit below: see resources.
            - --max_sessions=16
            - --session_idle_timeout_s=300
            - --shutdown_grace_s=20
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          # The standard grpc.health.v1 service on the API port (plaintext;
          # with TLS on the API, serve health on a separate plaintext port
          # and point the probes there). NOT_SERVING while draining takes the
          # pod out of the endpoints at once.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 1
            failureThreshold: 30
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 1
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 5
            # A server busy with 16 sessions still answers health from a
            # gRPC thread; 3 misses is a hung process.
            failureThreshold: 3
          lifecycle:
            preStop:
              # Endpoints and client DNS caches catch up before the server
              # starts refusing new sessions.
              exec:
                command: ["/bin/sleep", "5"]
          # Memory, measured with vo_server --workers=2 --engine_threads=1 on
          # KITTI-size frames (1241x376, the repository's 30-frame clip):
          # 62 MB RSS for the idle process; +11 MB per open session that
          # has tracked a few frames; 4 concurrent streams peaked at 158 MB,
          # i.e. ~24 MB per active session (~20 MB each once idle with their
          # 30-frame trajectory). 16 sessions * 25 MB + 62 MB = ~460 MB:
          # request 512Mi; the 1Gi limit leaves room for long trajectories
          # and bigger images. CPU: one session tracks on ~1 core; two
          # workers keep two busy, more sessions queue on them.
          resources:
            requests:
              cpu: "2"
              memory: 512Mi
            limits:
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi

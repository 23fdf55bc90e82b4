# Headless: DNS returns every ready pod's address, so gRPC clients balance
# per connection themselves (dns:/// target with round_robin, or
# `vo_client batch --servers=` with one pod address each) and a Track
# stream stays on the pod that owns its session. A ClusterIP service would
# pin all streams of one channel to whichever pod kube-proxy picked.
apiVersion: v1
kind: Service
metadata:
  name: vo-server
  labels:
    app.kubernetes.io/name: vo-server
spec:
  clusterIP: None
  # Only pods whose readiness probe (grpc health) says SERVING.
  publishNotReadyAddresses: false
  selector:
    app.kubernetes.io/name: vo-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
    - name: metrics
      port: 9464
      targetPort: metrics
      protocol: TCP

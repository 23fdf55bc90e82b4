# Scale on CPU: tracking is CPU-bound, so utilisation follows the number of
# active sessions. Scale-up is quick; scale-down is slow and one pod at a
# time, since removing a pod ends its sessions (drained, but the clients
# must start those sequences again elsewhere).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: vo-server
  labels:
    app.kubernetes.io/name: vo-server
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: vo-server
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 30
      policies:
        - type: Pods
          value: 2
          periodSeconds: 60
    scaleDown:
      stabilizationWindowSeconds: 600
      policies:
        - type: Pods
          value: 1
          periodSeconds: 300

# Voluntary disruptions (node drains, upgrades) take one vo-server pod at a
# time, so sessions on the other pods keep running.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: vo-server
  labels:
    app.kubernetes.io/name: vo-server
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: vo-server

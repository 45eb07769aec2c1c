# At most one pod evicted at a time by voluntary disruptions (drains, upgrades).
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: aranet
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: aranet

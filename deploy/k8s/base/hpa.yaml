# Scale on CPU and on queued requests per pod (aranet_queue_depth, served to the custom metrics
# API by prometheus-adapter: docs/operations.md). Up fast, down slowly.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: aranet
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: aranet
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
    - type: Pods
      pods:
        metric:
          name: aranet_queue_depth
        target:
          # Two full batches (max_batch = 4) waiting per pod on average.
          type: AverageValue
          averageValue: "8"
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 0
      policies:
        - type: Percent
          value: 100
          periodSeconds: 30
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 1
          periodSeconds: 60

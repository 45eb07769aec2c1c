# Strategic merge patch: 3 to 20 pods; queue target two batches of 8.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: aranet
spec:
  minReplicas: 3
  maxReplicas: 20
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
          type: AverageValue
          averageValue: "16"

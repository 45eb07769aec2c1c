# Prometheus Operator scrape of /metrics through the HTTP Service.
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: aranet
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: aranet
      app.kubernetes.io/component: http
  endpoints:
    - port: http
      path: /metrics
      interval: 15s
      scrapeTimeout: 10s

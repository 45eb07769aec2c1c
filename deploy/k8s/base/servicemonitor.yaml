# Prometheus Operator scrape of /metrics on the plain ops port of the HTTP Service.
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
    - port: ops
      path: /metrics
      interval: 15s
      scrapeTimeout: 10s

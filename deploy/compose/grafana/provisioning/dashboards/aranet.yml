# Grafana dashboard provider: loads deploy/compose/grafana/dashboards/*.json at start.
apiVersion: 1
providers:
  - name: aranet
    folder: aranet
    type: file
    disableDeletion: true
    allowUiUpdates: false
    options:
      path: /var/lib/grafana/dashboards

# Prometheus for the compose stack: scrapes aranet's /metrics (on its plain ops port) and itself,
# evaluates the aranet alert rules.
global:
  scrape_interval: 5s
  evaluation_interval: 15s

rule_files:
  - alerts.yml

scrape_configs:
  - job_name: aranet
    metrics_path: /metrics
    static_configs:
      - targets: ["aranet:8081"]
  - job_name: prometheus
    static_configs:
      - targets: ["localhost:9090"]

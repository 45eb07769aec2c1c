# aranet + Prometheus (scraping it, with the alert rules) + Grafana (provisioned dashboard).
#   docker compose -f deploy/compose/compose.yaml up --build
# Published on 127.0.0.1 only: aranet 8080 (HTTP) / 8081 (ops: /metrics, /healthz, /readyz) /
# 50051 (gRPC), Prometheus 9090, Grafana 3000. TLS on HTTP and gRPC: add compose.tls.yaml.
name: aranet
services:
  aranet:
    build:
      context: ../..
      dockerfile: Dockerfile
    image: aranet:0.1.0
    # The mounted aranet.toml puts the plain ops listener (probed by the image's HEALTHCHECK,
    # scraped by Prometheus) on 8081.
    command: ["serve", "--models", "/opt/aranet/models", "--config", "/etc/aranet/aranet.toml"]
    volumes:
      - ../k8s/base/aranet.toml:/etc/aranet/aranet.toml:ro
    ports:
      - "127.0.0.1:8080:8080"
      - "127.0.0.1:8081:8081"
      - "127.0.0.1:50051:50051"
    # shutdown_grace_s (25) + margin.
    stop_grace_period: 30s
    restart: unless-stopped
    deploy:
      resources:
        limits:
          cpus: "2"
          memory: 2g

  prometheus:
    image: prom/prometheus:v2.55.1
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.retention.time=7d
      - --web.enable-lifecycle
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./prometheus/alerts.yml:/etc/prometheus/alerts.yml:ro
      - prometheus-data:/prometheus
    ports:
      - "127.0.0.1:9090:9090"
    depends_on:
      - aranet
    restart: unless-stopped

  grafana:
    image: grafana/grafana:11.6.0
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /var/lib/grafana/dashboards/aranet.json
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/var/lib/grafana/dashboards:ro
      - grafana-data:/var/lib/grafana
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      - prometheus
    restart: unless-stopped

volumes:
  prometheus-data:
  grafana-data:

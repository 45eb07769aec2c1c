# TLS on aranet's HTTP and gRPC ports; the ops port (8081: healthcheck, Prometheus) stays plain.
#   docker compose -f deploy/compose/compose.yaml -f deploy/compose/compose.tls.yaml up --build
# Put tls.crt and tls.key (PEM; for mTLS also ca.crt) in deploy/compose/certs/ first
# (certs/README.md). Replacing the files is picked up within tls_reload_interval_s (10 s), or at
# once with `docker compose kill -s HUP aranet`.
services:
  aranet:
    environment:
      ARANET_TLS_CERT: /etc/aranet/tls/tls.crt
      ARANET_TLS_KEY: /etc/aranet/tls/tls.key
      # mTLS for scanner gateways: uncomment to require client certificates from this CA.
      # ARANET_TLS_CLIENT_CA: /etc/aranet/tls/ca.crt
    volumes:
      - ./certs:/etc/aranet/tls:ro

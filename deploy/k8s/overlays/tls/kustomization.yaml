# TLS overlay: HTTP and gRPC under TLS with a cert-manager certificate (certificate.yaml) in the
# Secret aranet-tls, mounted as a directory so that the kubelet's symlink swap on renewal reaches
# the pod and aranet reloads it without a restart (tls_reload_interval_s). Probes and the
# Prometheus scrape stay on the plain ops port (base aranet.toml `metrics`). For mTLS of scanner
# gateways add ARANET_TLS_CLIENT_CA (docs/operations.md, "TLS and mTLS").
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
  - certificate.yaml
patches:
  - path: deployment-tls.yaml
  # The gRPC Services speak h2 over TLS now, not cleartext h2c.
  - target:
      kind: Service
      name: aranet-grpc.*
    patch: |-
      - op: remove
        path: /spec/ports/0/appProtocol

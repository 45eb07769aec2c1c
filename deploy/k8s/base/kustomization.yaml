# aranet base: Deployment, Services (HTTP, gRPC, headless gRPC), HPA, PDB, ServiceMonitor and
# the TOML config as a hashed ConfigMap (a config change rolls the pods).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/name: aranet
      app.kubernetes.io/part-of: aranet
    includeSelectors: true
resources:
  - deployment.yaml
  - services.yaml
  - hpa.yaml
  - pdb.yaml
  - servicemonitor.yaml
configMapGenerator:
  - name: aranet-config
    files:
      - aranet.toml

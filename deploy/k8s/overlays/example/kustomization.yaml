# Example plant overlay: own namespace, pinned image from a registry, 4-core pods batching 8,
# wider autoscaling range. Copy it per site and change what differs.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: aranet-example
resources:
  - namespace.yaml
  - ../../base
images:
  - name: aranet
    newName: registry.example.com/rail/aranet
    newTag: 0.1.0
configMapGenerator:
  - name: aranet-config
    behavior: replace
    files:
      - aranet.toml
patches:
  - path: deployment-4-cores.yaml
  - path: hpa-range.yaml

# A KServe ServingRuntime for aranet (docs/operations.md "KServe"): any InferenceService whose
# model format is `aranet` runs on it. KServe puts the storageUri's content at /mnt/models,
# which aranet reads as its model repository (a folder of model directories), and names the
# InferenceService's model the default one. One port serves REST (KServe's v2 protocol is
# aranet's Open Inference Protocol at /v2) with /metrics, /healthz and /readyz beside it, so
# Knative's single-port rule holds; gRPC is the `grpc-v2` variant on the same image.
apiVersion: serving.kserve.io/v1alpha1
kind: ServingRuntime
metadata:
  name: aranet
  annotations:
    prometheus.kserve.io/port: "8080"
    prometheus.kserve.io/path: /metrics
spec:
  supportedModelFormats:
    - name: aranet
      version: "1"
      autoSelect: true
  protocolVersions:
    - v2
    - grpc-v2
  multiModel: false
  containers:
    - name: kserve-container
      image: registry.example.com/aranet:0.1.0
      args:
        - serve
        - --models
        - /mnt/models
        - --default-model
        - "{{.Name}}"
        - --http
        - 0.0.0.0:8080
      env:
        - name: ARANET_LOG_FORMAT
          value: json
        # Batches of 4 on the pod's 2 cores (as deploy/k8s/base/aranet.toml); the
        # InferenceService's concurrency target is one such batch.
        - name: ARANET_MAX_BATCH
          value: "4"
      ports:
        - containerPort: 8080
          protocol: TCP
      readinessProbe:
        httpGet:
          path: /readyz
          port: 8080
        periodSeconds: 5
        failureThreshold: 3
      resources:
        requests:
          cpu: "2"
          memory: 2Gi
        limits:
          cpu: "2"
          memory: 2Gi
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        allowPrivilegeEscalation: false
        readOnlyRootFilesystem: true
        capabilities:
          drop:
            - ALL

# An InferenceService of the shipped model on the aranet ServingRuntime (servingruntime.yaml).
# storageUri holds a model repository: here a PVC whose `repository/` folder contains the
# model directory `aranet-rail/` (models/aranet-rail of a release, copied in); s3:// or gs://
# URIs of the same layout work as well. Its name is the model's: KServe passes it to the
# runtime as the default model, and clients call /v2/models/aranet-rail/infer.
apiVersion: serving.kserve.io/v1beta1
kind: InferenceService
metadata:
  name: aranet-rail
spec:
  predictor:
    minReplicas: 1
    maxReplicas: 4
    scaleMetric: concurrency
    scaleTarget: 4
    model:
      modelFormat:
        name: aranet
        version: "1"
      runtime: aranet
      protocolVersion: v2
      storageUri: pvc://aranet-models/repository

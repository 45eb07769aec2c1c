# Strategic merge patch: 4 whole cores and more memory for batches of 8.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: aranet
spec:
  template:
    spec:
      containers:
        - name: aranet
          resources:
            requests:
              cpu: "4"
              memory: 3Gi
            limits:
              cpu: "4"
              memory: 3Gi

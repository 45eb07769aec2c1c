# Strategic merge patch: the certificate Secret as a directory, and the tls_* keys pointing
# into it (ARANET_* variables: the base aranet.toml stays as it is).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: aranet
spec:
  template:
    spec:
      containers:
        - name: aranet
          env:
            - name: ARANET_TLS_CERT
              value: /etc/aranet/tls/tls.crt
            - name: ARANET_TLS_KEY
              value: /etc/aranet/tls/tls.key
          volumeMounts:
            - name: tls
              mountPath: /etc/aranet/tls
              readOnly: true
      volumes:
        - name: tls
          secret:
            secretName: aranet-tls
            defaultMode: 0440

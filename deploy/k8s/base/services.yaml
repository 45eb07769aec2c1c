# HTTP (REST, OIP v2 REST; ops: /metrics, /healthz, /readyz, always plain) and gRPC Services. gRPC multiplexes every call of a client
# over one long-lived HTTP/2 connection, which a ClusterIP (L4) Service pins to one pod: use the
# headless Service with client-side round-robin, or an L7 proxy/mesh in front of aranet-grpc.
apiVersion: v1
kind: Service
metadata:
  name: aranet
  labels:
    app.kubernetes.io/component: http
spec:
  type: ClusterIP
  ports:
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
    - name: ops
      port: 8081
      targetPort: ops
      protocol: TCP
---
apiVersion: v1
kind: Service
metadata:
  name: aranet-grpc
  labels:
    app.kubernetes.io/component: grpc
spec:
  type: ClusterIP
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
---
apiVersion: v1
kind: Service
metadata:
  name: aranet-grpc-headless
  labels:
    app.kubernetes.io/component: grpc-headless
spec:
  clusterIP: None
  publishNotReadyAddresses: false
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c

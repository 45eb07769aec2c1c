# The aranet pods: one inference worker per requested core, probes on /healthz and /readyz of
# the plain ops port (aranet.toml `metrics`: it stays plain HTTP when TLS is on, overlays/tls),
# graceful drain on SIGTERM within shutdown_grace_s (aranet.toml).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: aranet
spec:
  replicas: 2
  revisionHistoryLimit: 5
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8081"
        prometheus.io/path: /metrics
    spec:
      # preStop sleep (5) + shutdown_grace_s (25) + margin (5).
      terminationGracePeriodSeconds: 35
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: aranet
      containers:
        - name: aranet
          image: aranet:0.1.0
          imagePullPolicy: IfNotPresent
          args:
            - serve
            - --models
            - /opt/aranet/models
            - --config
            - /etc/aranet/aranet.toml
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: ops
              containerPort: 8081
              protocol: TCP
          # Guaranteed QoS (requests == limits): whole cores for the inference workers, no
          # CFS throttling in the middle of a batch.
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 2Gi
          startupProbe:
            httpGet:
              path: /healthz
              port: ops
            periodSeconds: 2
            failureThreshold: 60
          livenessProbe:
            httpGet:
              path: /healthz
              port: ops
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          readinessProbe:
            httpGet:
              path: /readyz
              port: ops
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          lifecycle:
            # Give endpoint controllers and client-side balancers time to drop this pod
            # before SIGTERM makes it stop accepting.
            preStop:
              exec:
                command: ["sleep", "5"]
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/aranet
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: aranet-config
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi

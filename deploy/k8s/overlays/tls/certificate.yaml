# cert-manager Certificate for the aranet Services, issued by the plant's CA (a ClusterIssuer
# named plant-ca: change issuerRef to yours). cert-manager renews it 30 days before expiry into
# the Secret aranet-tls (tls.crt, tls.key, and ca.crt from a CA issuer).
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: aranet
spec:
  secretName: aranet-tls
  duration: 2160h
  renewBefore: 720h
  privateKey:
    algorithm: ECDSA
    size: 256
    rotationPolicy: Always
  usages:
    - server auth
  # The names clients dial (add the <service>.<namespace>.svc forms your clients use).
  dnsNames:
    - aranet
    - aranet-grpc
    - aranet-grpc-headless
  issuerRef:
    kind: ClusterIssuer
    name: plant-ca

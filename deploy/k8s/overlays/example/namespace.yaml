# Namespace of the example plant.
apiVersion: v1
kind: Namespace
metadata:
  name: aranet-example

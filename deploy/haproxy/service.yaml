# Where clients connect: plaintext gRPC (HTTP/2) on 8080, spread over the proxies.
apiVersion: v1
kind: Service
metadata:
  name: mambabev
  labels:
    app.kubernetes.io/name: mambabev
    app.kubernetes.io/component: proxy
spec:
  selector:
    app.kubernetes.io/name: mambabev
    app.kubernetes.io/component: proxy
  ports:
    - name: grpc
      port: 8080
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc

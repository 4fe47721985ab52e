# HAProxy as the replica set's front proxy in Kubernetes, instead of Envoy: haproxy.cfg (the file
# tests/replica_set_test.cpp runs) in a ConfigMap, a Deployment of two proxies and their Service.
#   kubectl apply -n <namespace> -k deploy/haproxy
# The proxies hold no session state (the hash picks the replica), so any number of them route
# alike; clients reach them at mambabev:8080.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
configMapGenerator:
  - name: mambabev-haproxy
    files:
      - haproxy.cfg

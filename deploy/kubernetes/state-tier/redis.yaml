# One Redis for the replicas' session snapshots. The values are caches of state that expires with
# the sessions' idle TTL, so nothing is persisted (no RDB, no AOF): a restarted Redis is empty and
# costs each session one scene restart, as without the tier. maxmemory bounds it; past it Redis
# evicts the snapshots nearest their expiry (volatile-ttl), never refusing a write.
# Size: one snapshot is bev_h * bev_w * embed_dims * 2 bytes plus ~200 (tiny: 1.28 MB, base:
# 20.5 MB); hold replicas x --max_sessions of them.
apiVersion: v1
kind: Service
metadata:
  name: mambabev-redis
  labels:
    app.kubernetes.io/name: mambabev
    app.kubernetes.io/component: session-state
spec:
  selector:
    app.kubernetes.io/name: mambabev
    app.kubernetes.io/component: session-state
  ports:
    - name: redis
      port: 6379
      targetPort: redis
      protocol: TCP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: mambabev-redis
  labels:
    app.kubernetes.io/name: mambabev
    app.kubernetes.io/component: session-state
spec:
  serviceName: mambabev-redis
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: mambabev
      app.kubernetes.io/component: session-state
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mambabev
        app.kubernetes.io/component: session-state
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        runAsGroup: 999
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: redis
          image: redis:7.0
          imagePullPolicy: IfNotPresent
          args:
            - --port
            - "6379"
            - --save
            - ""
            - --appendonly
            - "no"
            - --maxmemory
            - 3gb
            - --maxmemory-policy
            - volatile-ttl
          ports:
            - name: redis
              containerPort: 6379
              protocol: TCP
          readinessProbe:
            exec:
              command: ["redis-cli", "ping"]
            periodSeconds: 5
          livenessProbe:
            tcpSocket:
              port: redis
            periodSeconds: 10
          resources:
            requests:
              cpu: "1"
              memory: 3584Mi
            limits:
              cpu: "2"
              memory: 4Gi
          securityContext:
            runAsNonRoot: true
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        # Redis's working directory; nothing is persisted in it.
        - name: data
          emptyDir: {}

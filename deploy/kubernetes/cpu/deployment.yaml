# mambabev-server on CPU nodes (image built with LIBTORCH_VARIANT=cpu).
#
# Weights: the PersistentVolumeClaim "mambabev-weights" (ReadOnlyMany) holds the safetensors file
# named by --weights; --preset must be the preset those weights were trained for.
#
# Shutdown: on deletion the pod leaves the headless Service's DNS records at once; preStop waits
# 10 s, long enough for Envoy's DNS refresh (5 s, behind CoreDNS's 5 s cache) to stop routing new
# calls to it, while streams already open on it keep running. Then the kubelet sends SIGTERM: the
# server reports NOT_SERVING, refuses new frames with UNAVAILABLE, finishes the queued and running
# ones, closes its streams and exits within --shutdown_grace_ms. terminationGracePeriodSeconds
# counts from the start of preStop and covers preStop + that grace + a margin (10 + 10 + 10 s).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mambabev
  labels:
    app.kubernetes.io/name: mambabev
    app.kubernetes.io/component: server
spec:
  replicas: 2
  revisionHistoryLimit: 5
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  selector:
    matchLabels:
      app.kubernetes.io/name: mambabev
      app.kubernetes.io/component: server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mambabev
        app.kubernetes.io/component: server
    spec:
      automountServiceAccountToken: false
      terminationGracePeriodSeconds: 30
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
              app.kubernetes.io/name: mambabev
              app.kubernetes.io/component: server
      containers:
        - name: server
          image: mambabev-server:cpu
          imagePullPolicy: IfNotPresent
          args:
            - --listen=0.0.0.0:50051
            - --metrics_listen=0.0.0.0:9464
            # One JSON object per line for the cluster's log shipper (docs/operations.md, Logs).
            - --log_format=json
            - --preset=tiny
            - --weights=/models/mambabev-tiny.safetensors
            - --device=cpu
            - --threads=4
            - --preprocess_threads=2
            - --max_batch_size=4
            - --max_queued_frames=64
            - --max_sessions=64
            - --max_concurrent_streams=256
            - --max_session_fps=50
            - --shutdown_grace_ms=10000
          env:
            # OpenBLAS and OpenMP would otherwise start one thread per node core.
            - name: OMP_NUM_THREADS
              value: "4"
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          # Health is SERVING only while the model is loaded, the worker is healthy and the server
          # is not draining. The startup probe gives the model up to 5 minutes to load; after
          # that a worker that stays broken for 30 s gets the container restarted.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 3
            successThreshold: 1
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          lifecycle:
            preStop:
              exec:
                command: ["/bin/sleep", "10"]
          resources:
            requests:
              cpu: "4"
              memory: 6Gi
            limits:
              cpu: "4"
              memory: 8Gi
          securityContext:
            runAsNonRoot: true
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: weights
              mountPath: /models
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: weights
          persistentVolumeClaim:
            claimName: mambabev-weights
            readOnly: true
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi

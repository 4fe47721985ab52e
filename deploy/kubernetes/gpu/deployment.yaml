# mambabev-server on GPU nodes (image built with LIBTORCH_VARIANT=cuda): one GPU per replica,
# scheduled through the NVIDIA device plugin's nvidia.com/gpu resource.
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
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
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
          image: mambabev-server:cuda
          imagePullPolicy: IfNotPresent
          args:
            - --listen=0.0.0.0:50051
            - --metrics_listen=0.0.0.0:9464
            # One JSON object per line for the cluster's log shipper (docs/operations.md, Logs).
            - --log_format=json
            - --preset=base
            - --weights=/models/mambabev-base.safetensors
            - --device=cuda
            - --threads=4
            - --preprocess_threads=2
            - --max_batch_size=8
            - --max_queued_frames=64
            - --max_sessions=64
            # 64 of the base preset's 200 x 200 x 256 float32 maps (41 MB each) need 2.6 GB; the
            # default 1 GiB would hold 26 (check_manifests.py runs --print_capacity on these args).
            - --max_state_bytes=2684354560
            - --max_concurrent_streams=256
            - --max_session_fps=50
            - --shutdown_grace_ms=10000
          env:
            # CPU-side work (preprocessing, OpenMP regions) stays within the CPU request.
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
              memory: 12Gi
              nvidia.com/gpu: 1
            limits:
              cpu: "4"
              memory: 16Gi
              nvidia.com/gpu: 1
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

# Optional: the session state tier (docs/operations.md, "Session state on Redis"). Adds one Redis
# (redis.yaml) and points every replica at it, so that a session continues with its history when
# its replica drains (rollout, scale-down) or crashes (losing at most --session_state_sync_every
# frames of history). Enable it in a variant with
#   cd deploy/kubernetes/cpu && kustomize edit add component ../state-tier
# With a managed Redis instead, drop redis.yaml from the resources below and set the address in
# the patch. Sync every frame suits the CPU variant's tiny preset (about 1 ms a snapshot); the GPU
# variant's base preset takes about 72 ms a snapshot, so one writer keeps up with ~13 a second:
# for 64 sessions at 10 Hz set --session_state_sync_every=50 or more (docs/operations.md).
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component
resources:
  - redis.yaml
patches:
  - target:
      kind: Deployment
      name: mambabev
    patch: |-
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --session_state_redis=mambabev-redis:6379
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --session_state_sync_every=1

#!/usr/bin/env bash
# Side by side in one run: our ResNet-50 (mambabev-bench --suite=backbone) and torchvision's
# (bench/torchvision_resnet50.py) on the same 6x3x480x800 input with the same thread count.
# Prints both suites' JSON lines, then one {"bench": "backbone_ratio", ...} line per variant of
# ours: torchvision's TorchScript optimize_for_inference time divided by ours (> 1: ours faster).
# Python runs with the allocator thresholds our binaries set for themselves
# (model/core/allocator.h), so both sides reuse large buffers from the heap.
#   bench/backbone_vs_torchvision.sh [THREADS] [REPEATS]
set -euo pipefail
cd "$(dirname "$0")/.."
threads=${1:-$(nproc)}
repeats=${2:-5}
out=$(mktemp)
trap 'rm -f "$out"' EXIT
build/bin/mambabev-bench --suite=backbone --threads="$threads" --repeats="$repeats" | tee -a "$out"
MALLOC_MMAP_THRESHOLD_=268435456 MALLOC_TRIM_THRESHOLD_=536870912 \
  /usr/bin/python3 bench/torchvision_resnet50.py --threads="$threads" --repeats="$repeats" | tee -a "$out"
/usr/bin/python3 - "$out" <<'PY'
import json, sys
records = [json.loads(line) for line in open(sys.argv[1]) if line.startswith("{")]
ours = [r for r in records if r["bench"] == "backbone"]
theirs = {r["variant"]: r["median_ms"] for r in records if r["bench"] == "torchvision_resnet50"}
reference = min(theirs.values())
best = min(theirs, key=theirs.get)
for r in ours:
    print(json.dumps({"bench": "backbone_ratio", "ours": r["variant"], "ours_ms": r["median_ms"],
                      "torchvision": best, "torchvision_ms": reference,
                      "speedup_vs_torchvision": round(reference / r["median_ms"], 3)}))
PY

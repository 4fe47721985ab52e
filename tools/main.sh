#!/usr/bin/env bash
# Sets everything up and runs the main job on the built-in default: starts mambabev-server with
# its default model (model/default: config small-stride8-bev50 trained on synthetic scenes),
# renders a synthetic six-camera scene it never saw, streams it through the server with
# `mambabev-client stream` (a line per frame; results, a nuScenes submission and pictures under
# build/demo/run: the BEV plots draw detections orange over the ground truth green), scores the
# detections against the scene's ground truth with `mambabev-eval detection`, prints the
# server's frame counters from /metrics, and stops the server with SIGTERM (it drains and exits
# 0). While it runs, the live viewer's page is at http://127.0.0.1:8765/ (docs/viewer.md). Extra
# arguments go to the server.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh

demo=build/demo
port=50051
metrics=9464
viewer=8765
rm -rf "$demo" && mkdir -p "$demo"
# Seed 101: a held-out scene of docs/results.md (the default model trained on seed 1's scenes).
build/bin/mambabev-scene synth --out="$demo/scene" --frames=20 --seed=101 --width=448 --height=252

build/bin/mambabev-server --listen="127.0.0.1:$port" --metrics_listen="127.0.0.1:$metrics" \
  --viewer_listen="127.0.0.1:$viewer" "$@" \
  2> >(tee "$demo/server.log" >&2) &
server=$!
trap 'kill -TERM "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true' EXIT

for _ in $(seq 1 600); do
  build/bin/mambabev-client info --server="127.0.0.1:$port" --attempts=1 >/dev/null 2>&1 && break
  kill -0 "$server" 2>/dev/null || { echo "main: the server exited" >&2; exit 1; }
  sleep 0.2
done

echo "== watch it live: http://127.0.0.1:$viewer/ (Foxglove Studio: ws://127.0.0.1:$viewer)"
build/bin/mambabev-client stream --server="127.0.0.1:$port" --scene="$demo/scene" \
  --out="$demo/run" --video
echo "== detections against the scene's ground truth"
build/bin/mambabev-eval detection --scenes="$demo/scene" --pred="$demo/run/submission.json" |
  grep -E '^(mAP|NDS|mATE|mASE|mAOE|mAVE|mAAE):'
echo "== server metrics"
curl -s "http://127.0.0.1:$metrics/metrics" |
  grep -E '^mambabev_(frames_total\{code="OK"\}|frame_latency_seconds_(sum|count)|batch_size_sum|sessions_active) '
echo "== outputs in $demo/run"
ls "$demo/run"

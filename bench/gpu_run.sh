#!/usr/bin/env bash
# The GPU measurements of docs/benchmarks.md in one command, for a machine with a CUDA GPU and
# PyTorch (its LibTorch and CMake package; no gRPC, OpenCV or Debian packages needed): builds
# model/ and mambabev-bench against that LibTorch, then runs on the GPU, in float32 and in
# float16: the Mamba2 suite (scan sequential vs chunked and the whole block at L = 2500 and
# 40000) and the forward suite for the tiny and base presets at batch 1 and 2. One JSON record
# per line to OUT_FILE (and stdout); a failing build or run stops with its status.
#
#   bench/gpu_run.sh [OUT_FILE=build-gpu/gpu_bench.jsonl]
#   CXX_STANDARD=20 bench/gpu_run.sh     # for a LibTorch whose headers need C++20
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-build-gpu/gpu_bench.jsonl}
prefix=$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')
python3 -c 'import torch; print("torch", torch.__version__, "cuda", torch.version.cuda, torch.cuda.get_device_name(0))'
generator=()
command -v ninja >/dev/null && generator=(-G Ninja)
cmake -S . -B build-gpu "${generator[@]}" -DCMAKE_BUILD_TYPE=Release -DMAMBABEV_MODEL_ONLY=ON \
  -DCMAKE_CXX_STANDARD="${CXX_STANDARD:-17}" -DCMAKE_PREFIX_PATH="$prefix" >/dev/null
cmake --build build-gpu --target mambabev-bench -j"$(nproc)"
mkdir -p "$(dirname "$out")"
: > "$out"
for dtype in float32 float16; do
  build-gpu/bin/mambabev-bench --device=cuda --dtype="$dtype" --full --suite=mamba2 --repeats=10 | tee -a "$out"
  build-gpu/bin/mambabev-bench --device=cuda --dtype="$dtype" --suite=forward --presets=tiny,base \
    --batch_sizes=1,2 --repeats=10 | tee -a "$out"
done

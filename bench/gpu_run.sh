#!/usr/bin/env bash
# The GPU measurements of docs/benchmarks.md in one command, for a machine with a CUDA GPU and
# PyTorch (its LibTorch and CMake package; no gRPC or OpenCV needed): builds model/ and
# mambabev-bench against that LibTorch, then runs on the GPU, in float32 and in float16: the
# Mamba2 suite (scan sequential vs chunked and the whole block at L = 2500 and 40000) and the
# forward suite for the tiny and base presets at batch 1 and 2. One JSON record per line to
# OUT_FILE (and stdout); a failing build or run stops with its status.
#
# Besides LibTorch, model/ needs two things a PyTorch machine may lack, both looked for first:
#   nlohmann-json (header-only, 3.9+): its CMake package (apt nlohmann-json3-dev, conda
#     nlohmann_json, or one inside a pip package), else the header nlohmann/json.hpp in the
#     compiler's include dirs, $NLOHMANN_JSON_INCLUDE_DIR, Python's site-packages (pip install
#     nlohmann-json) or LibTorch's include dirs.
#   OpenSSL's libcrypto with its headers (SHA-256 of weights files): apt libssl-dev (the runtime
#     libssl3 alone is not enough), dnf openssl-devel, or conda openssl ($CONDA_PREFIX), or
#     $OPENSSL_ROOT_DIR.
# Either missing stops the script before CMake with what to install.
#
#   bench/gpu_run.sh [OUT_FILE=build-gpu/gpu_bench.jsonl]
#   bench/gpu_run.sh --check-deps        # only look for the two and print what CMake is given
#   CXX_STANDARD=20 bench/gpu_run.sh     # for a LibTorch whose headers need C++20
set -euo pipefail
cd "$(dirname "$0")/.."

cxx=${CXX:-c++}
hints=()  # CMake -D options for the two dependencies

# The directory the compiler takes HEADER from (nothing when it finds none): compiler_dir HEADER [FLAGS].
compiler_dir() {
  local header=$1
  shift
  printf '#include <%s>\n' "$header" |
    "$cxx" -x c++ -std=c++17 -M "$@" - 2>/dev/null | tr ' \\' '\n\n' | grep -m1 "/$header\$" |
    sed "s|/$header\$||" || true
}

# Python's site-packages and LibTorch's include dirs, where pip puts headers.
python_dirs() {
  python3 - <<'PY' 2>/dev/null || true
import site
dirs = list(site.getsitepackages()) + [site.getusersitepackages()]
try:
    from torch.utils.cpp_extension import include_paths
    dirs += include_paths()
except Exception:
    pass
print("\n".join(dirs))
PY
}

find_nlohmann() {
  local d config header
  # Its CMake package: where CMake looks by itself, under $CONDA_PREFIX, inside a pip package.
  for d in /usr/share/cmake /usr/lib/cmake /usr/lib/*/cmake /usr/local/share/cmake /usr/local/lib/cmake; do
    [ -f "$d/nlohmann_json/nlohmann_jsonConfig.cmake" ] && { echo "nlohmann-json: CMake package in $d/nlohmann_json"; return; }
  done
  for d in ${CONDA_PREFIX:+"$CONDA_PREFIX"} $(python_dirs); do
    [ -d "$d" ] || continue
    config=$(find "$d" -maxdepth 6 -name nlohmann_jsonConfig.cmake -print -quit 2>/dev/null || true)
    if [ -n "$config" ]; then
      hints+=(-Dnlohmann_json_DIR="$(dirname "$config")")
      echo "nlohmann-json: CMake package in $(dirname "$config")"
      return
    fi
  done
  # The header alone.
  d=${NLOHMANN_JSON_INCLUDE_DIR:-$(compiler_dir nlohmann/json.hpp)}
  if [ -z "$d" ]; then
    for d in ${CONDA_PREFIX:+"$CONDA_PREFIX/include"} $(python_dirs) ""; do
      [ -n "$d" ] && [ -d "$d" ] || continue
      header=$(find "$d" -maxdepth 5 -path '*/nlohmann/json.hpp' -print -quit 2>/dev/null || true)
      [ -n "$header" ] && { d=${header%/nlohmann/json.hpp}; break; }
    done
  fi
  if [ -z "$d" ] || [ ! -f "$d/nlohmann/json.hpp" ]; then
    echo "gpu_run.sh: nlohmann-json (header-only, 3.9 or newer) not found: apt-get install" \
      "nlohmann-json3-dev, conda install nlohmann_json or pip install nlohmann-json, or" \
      "NLOHMANN_JSON_INCLUDE_DIR=<dir holding nlohmann/json.hpp> bench/gpu_run.sh" >&2
    exit 1
  fi
  hints+=(-DMAMBABEV_NLOHMANN_INCLUDE_DIR="$d")
  echo "nlohmann-json: header $d/nlohmann/json.hpp"
}

find_openssl() {
  local root=${OPENSSL_ROOT_DIR:-}
  if [ -z "$root" ] && [ -n "$(compiler_dir openssl/evp.h)" ]; then
    echo "OpenSSL: headers in $(compiler_dir openssl/evp.h)"
    return
  fi
  [ -z "$root" ] && [ -n "${CONDA_PREFIX:-}" ] && [ -f "$CONDA_PREFIX/include/openssl/evp.h" ] && root=$CONDA_PREFIX
  if [ -z "$root" ] || [ ! -f "$root/include/openssl/evp.h" ]; then
    echo "gpu_run.sh: OpenSSL's development files (openssl/evp.h, libcrypto) not found:" \
      "apt-get install libssl-dev (Debian, Ubuntu), dnf install openssl-devel or conda install" \
      "openssl, or OPENSSL_ROOT_DIR=<prefix with include/openssl> bench/gpu_run.sh" >&2
    exit 1
  fi
  hints+=(-DOPENSSL_ROOT_DIR="$root")
  echo "OpenSSL: $root"
}

find_nlohmann
find_openssl
if [ "${1:-}" = --check-deps ]; then
  echo "CMake options: ${hints[*]:-(none)}"
  exit 0
fi

out=${1:-build-gpu/gpu_bench.jsonl}
prefix=$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')
python3 -c 'import torch; print("torch", torch.__version__, "cuda", torch.version.cuda, torch.cuda.get_device_name(0))'
generator=()
command -v ninja >/dev/null && generator=(-G Ninja)
cmake -S . -B build-gpu "${generator[@]}" -DCMAKE_BUILD_TYPE=Release -DMAMBABEV_MODEL_ONLY=ON \
  -DCMAKE_CXX_STANDARD="${CXX_STANDARD:-17}" -DCMAKE_PREFIX_PATH="$prefix" ${hints[@]+"${hints[@]}"} >/dev/null
cmake --build build-gpu --target mambabev-bench -j"$(nproc)"
mkdir -p "$(dirname "$out")"
: > "$out"
for dtype in float32 float16; do
  build-gpu/bin/mambabev-bench --device=cuda --dtype="$dtype" --full --suite=mamba2 --repeats=10 | tee -a "$out"
  build-gpu/bin/mambabev-bench --device=cuda --dtype="$dtype" --suite=forward --presets=tiny,base \
    --batch_sizes=1,2 --repeats=10 | tee -a "$out"
done

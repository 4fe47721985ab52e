#!/usr/bin/env bash
# Installs every Debian package the project needs and configures + builds it.
# Usage: tools/setup.sh            (install packages, configure, build into build/)
# Idempotent: packages already installed are skipped by apt; the build is incremental.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libtorch-dev libopenblas0-openmp
  libgrpc++-dev libgrpc-dev protobuf-compiler protobuf-compiler-grpc libprotobuf-dev
  libopencv-dev libjpeg-dev
  libabsl-dev
  prometheus-cpp-dev libmicrohttpd-dev libhiredis-dev
  libgtest-dev libgmock-dev
  nlohmann-json3-dev libssl-dev libspdlog-dev
  libboost-dev chromium
  prometheus openssl curl yamllint haproxy redis-server
  clang libclang-rt-14-dev
  python3-torch python3-torchvision python3-numpy python3-grpcio python3-grpc-tools python3-protobuf python3-pil
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -q
  $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# npm packages the tests use (tools/node/package.json), at the versions its lock file pins.
# The stamp is the lock file the installed tree came from.
stamp=tools/node/node_modules/.installed-from-lock.json
if ! cmp -s tools/node/package-lock.json "$stamp"; then
  npm ci --prefix tools/node --no-audit --no-fund
  cp tools/node/package-lock.json "$stamp"
fi

cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build --parallel "$(nproc)"

# syntax=docker/dockerfile:1
#
# Container image of mambabev-server.
#
#   docker build -t mambabev-server:cpu .
#   docker build -t mambabev-server:cuda --build-arg LIBTORCH_VARIANT=cuda .
#
# Build arguments:
#   LIBTORCH_VARIANT   cpu (default): Debian bookworm's LibTorch 1.13 (libtorch-dev at build time,
#                      libtorch1.13 at run time), BLAS from OpenBLAS (OpenMP build).
#                      cuda: PyTorch's CUDA LibTorch (LIBTORCH_CUDA_URL) unpacked in /opt/libtorch
#                      and found by CMake through CMAKE_PREFIX_PATH, compiled against NVIDIA's CUDA
#                      toolkit for Debian 12 (CUDA_TOOLKIT_PACKAGE). The LibTorch archive carries
#                      the CUDA runtime, cuBLAS and cuDNN; the driver (libcuda.so.1) comes from the
#                      node through the NVIDIA container toolkit. Run it with --device=cuda.
#   LIBTORCH_CUDA_URL  cxx11-ABI "shared-with-deps" LibTorch archive (cuda variant only).
#   CUDA_TOOLKIT_PACKAGE  NVIDIA's toolkit package matching that archive's CUDA version.
#
# The build stage runs tools/setup.sh, the same script that sets up a development machine: it
# installs every Debian package the project needs and builds into build/ with Ninja. The runtime
# stage holds only the shared libraries the server loads, runs as the unprivileged user 10001 and
# serves gRPC on 50051 and Prometheus metrics on 9464 (/metrics).

ARG LIBTORCH_VARIANT=cpu
ARG LIBTORCH_CUDA_URL=https://download.pytorch.org/libtorch/cu124/libtorch-cxx11-abi-shared-with-deps-2.4.1%2Bcu124.zip
ARG CUDA_TOOLKIT_PACKAGE=cuda-toolkit-12-4

# ---------------------------------------------------------------------------------------------
# Build toolchains. Only the stage LIBTORCH_VARIANT names is built.

FROM debian:bookworm AS toolchain-cpu
ENV DEBIAN_FRONTEND=noninteractive
# The runtime stage copies /opt/libtorch/lib in both variants; here it stays empty.
RUN mkdir -p /opt/libtorch/lib

FROM debian:bookworm AS toolchain-cuda
ARG LIBTORCH_CUDA_URL
ARG CUDA_TOOLKIT_PACKAGE
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update -q \
 && apt-get install -y -q --no-install-recommends ca-certificates curl unzip \
 && curl -fsSL -o /tmp/cuda-keyring.deb \
      https://developer.download.nvidia.com/compute/cuda/repos/debian12/x86_64/cuda-keyring_1.1-1_all.deb \
 && dpkg -i /tmp/cuda-keyring.deb \
 && rm /tmp/cuda-keyring.deb \
 && apt-get update -q \
 && apt-get install -y -q --no-install-recommends "${CUDA_TOOLKIT_PACKAGE}" \
 && curl -fsSL -o /tmp/libtorch.zip "${LIBTORCH_CUDA_URL}" \
 && unzip -q /tmp/libtorch.zip -d /opt \
 && rm /tmp/libtorch.zip \
 && rm -rf /var/lib/apt/lists/*
# Protocol buffer headers that may ship inside the LibTorch archive would shadow Debian's, which
# the generated gRPC code is compiled against; LibTorch's public headers do not need them.
RUN rm -rf /opt/libtorch/include/google
ENV CUDA_HOME=/usr/local/cuda \
    PATH=/usr/local/cuda/bin:${PATH} \
    CMAKE_PREFIX_PATH=/opt/libtorch

# ---------------------------------------------------------------------------------------------
# Build: every Debian package of tools/setup.sh, then a Release build into /src/build.

FROM toolchain-${LIBTORCH_VARIANT} AS build
WORKDIR /src
COPY . .
RUN tools/setup.sh

# ---------------------------------------------------------------------------------------------
# Runtime libraries. gRPC, protobuf, abseil, libjpeg-turbo, OpenCV (core, imgproc, imgcodecs),
# prometheus-cpp (core), libmicrohttpd (the /metrics endpoint), spdlog and its fmt (the server's
# log, server/core/log.h) and OpenSSL's libcrypto (SHA-256 of the weights and of bearer tokens,
# base/sha256.h; libgrpc29 pulls libssl3 in too, named here so that the server's own need does not
# rest on that), hiredis (the session state tier's Redis client) and zlib (the snapshots' CRC) come
# from Debian in both variants.
# nlohmann-json and Boost.Beast + Asio (the live viewer) are header-only: nothing at run time.

FROM debian:bookworm-slim AS runtime-base
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update -q \
 && apt-get install -y -q --no-install-recommends \
      ca-certificates \
      libgrpc++1.51 libgrpc29 libprotobuf32 \
      libabsl20220623 \
      libjpeg62-turbo \
      libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 \
      libprometheus-cpp-core1.0 \
      libmicrohttpd12 \
      libhiredis0.14 zlib1g \
      libspdlog1.10 libfmt9 \
      libssl3 \
      libgomp1 \
 && rm -rf /var/lib/apt/lists/*

FROM runtime-base AS runtime-cpu
# libtorch1.13 is what Debian's libtorch-dev depends on; libopenblas0-openmp provides its BLAS.
RUN apt-get update -q \
 && apt-get install -y -q --no-install-recommends libtorch1.13 libopenblas0-openmp \
 && rm -rf /var/lib/apt/lists/*

FROM runtime-base AS runtime-cuda
ENV NVIDIA_DRIVER_CAPABILITIES=compute,utility
RUN echo /opt/libtorch/lib > /etc/ld.so.conf.d/libtorch.conf

# ---------------------------------------------------------------------------------------------
# The image.

FROM runtime-${LIBTORCH_VARIANT} AS runtime
COPY --from=build /opt/libtorch/lib /opt/libtorch/lib
COPY --from=build /src/build/bin/mambabev-server /usr/local/bin/mambabev-server
# The built-in trained model, at the path compiled into the server (MAMBABEV_DEFAULT_MODEL_DIR):
# without a model flag the server serves it.
COPY --from=build /src/model/default /src/model/default
# Fail the build when a shared library is missing. libcuda.so.1 belongs to the node's driver and
# is mounted into the container when it runs on a GPU.
RUN ldconfig \
 && ldd /usr/local/bin/mambabev-server > /tmp/ldd.txt \
 && if grep -v 'libcuda\.so' /tmp/ldd.txt | grep 'not found'; then exit 1; fi \
 && rm /tmp/ldd.txt \
 && groupadd --system --gid 10001 mambabev \
 && useradd --system --uid 10001 --gid 10001 --home-dir /nonexistent --no-create-home \
      --shell /usr/sbin/nologin mambabev
# Numeric, so that Kubernetes' runAsNonRoot can verify it.
USER 10001:10001
EXPOSE 50051 9464
ENTRYPOINT ["/usr/local/bin/mambabev-server"]

#!/usr/bin/env bash
# Sets everything up (Debian packages, configure, build) and runs the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
# --no-tests=error: a configure that registered no tests is a failure, not a pass.
ctest --test-dir build --output-on-failure --no-tests=error -j "$(nproc)" "$@"

#!/usr/bin/env bash
# Builds the server's own code and its multi-threaded tests with clang and a sanitizer
# (tests/sanitize) and runs them. Any failing test, sanitizer report, crash or hang exits non-zero.
#
#   tools/sanitize.sh address [MAIN_BUILD_DIR=build] [FUZZ_SECONDS=60]
#     AddressSanitizer + UndefinedBehaviorSanitizer: the session store, batcher, state tier and validator
#     tests, the gRPC service and storm tests, the client's scene stream test, the live viewer's
#     test (server/viewer), then the wire-frame fuzzer (conversion, validation, preprocessing)
#     from a seed corpus of real frames for FUZZ_SECONDS.
#   tools/sanitize.sh thread [MAIN_BUILD_DIR=build] [STORM_REPEATS=3]
#     ThreadSanitizer: the session store, batcher, state tier, gRPC service and storm tests, the client's
#     scene stream test and the live viewer's test, then the refused-and-accepted storm on eight
#     streams STORM_REPEATS more times.
set -euo pipefail
cd "$(dirname "$0")/.."
variant="${1:?usage: tools/sanitize.sh address|thread [MAIN_BUILD_DIR] [SECONDS|REPEATS]}"
main="$(cd "${2:-build}" && pwd)"
count="${3:-}"
out="$main/sanitize-$variant"

cmake -S tests/sanitize -B "$out" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_COMPILER=clang++ -DMAMBABEV_MAIN_BUILD="$main" -DMAMBABEV_SANITIZER="$variant" >/dev/null
cmake --build "$out" --parallel "$(nproc)"

export OMP_NUM_THREADS=1
run() {
  echo "== $1 ($variant)"
  "$out/$@" --gtest_brief=1
}

case "$variant" in
  address)
    seconds="${count:-60}"
    export ASAN_OPTIONS=abort_on_error=1:detect_leaks=1:strict_string_checks=1
    export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
    for test in session_store_test batcher_test batcher_log_test session_persistence_test \
        frame_validator_test grpc_service_test \
        grpc_storm_test scene_stream_test scene_sender_test foxglove_viewer_test; do
      run "$test"
    done
    echo "== frame_fuzzer for ${seconds}s"
    rm -rf "$out/corpus" "$out/seeds" && mkdir -p "$out/corpus" "$out/seeds"
    "$out/make_frame_seeds" "$out/seeds"
    # libjpeg's and protobuf's complaints about the mutated inputs are expected; drop them.
    "$out/frame_fuzzer" -max_total_time="$seconds" -timeout=20 -rss_limit_mb=4096 \
      -print_final_stats=1 -artifact_prefix="$out/" "$out/corpus" "$out/seeds" 2>&1 |
      grep -v -e '^Corrupt JPEG data' -e '^Premature end of JPEG' -e '^\[libprotobuf ERROR'
    ;;
  thread)
    repeats="${count:-3}"
    # Reports from inside the uninstrumented libraries (LibTorch, OpenMP, gRPC) are not ours;
    # every report that names a frame of this project's code fails the run.
    export TSAN_OPTIONS="halt_on_error=1:abort_on_error=1:second_deadlock_stack=1:ignore_noninstrumented_modules=1:suppressions=$PWD/tests/sanitize/tsan.supp"
    for test in session_store_test batcher_test batcher_log_test session_persistence_test \
        grpc_service_test grpc_storm_test \
        scene_stream_test scene_sender_test foxglove_viewer_test; do
      run "$test"
    done
    run grpc_storm_test --gtest_filter='*RefusedAndAccepted*' --gtest_repeat="$repeats"
    ;;
  *)
    echo "unknown variant $variant (address or thread)" >&2
    exit 2
    ;;
esac

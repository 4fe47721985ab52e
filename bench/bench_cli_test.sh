#!/usr/bin/env bash
# mambabev-bench's device and dtype flags on a CPU-only machine: a reduced-precision forward
# runs and says so in its record; CUDA and float16 (CUDA only) are refused with exit 2 and a
# message naming the problem; an unknown dtype, an unknown flag and a repeated one are usage
# errors; --help lists the flags.
#   bench_cli_test.sh PATH_TO_MAMBABEV_BENCH
set -uo pipefail
bench=$1
fail() { echo "FAIL: $*" >&2; exit 1; }

out=$("$bench" --suite=forward --presets=small --batch_sizes=1 --repeats=1 --threads=2 --dtype=bfloat16) ||
  fail "bfloat16 forward exited $?"
grep -q '"bench": "forward", "preset": "small", "batch": 1, "device": "cpu", "dtype": "bfloat16"' <<<"$out" ||
  fail "no bfloat16 forward record in: $out"

err=$("$bench" --suite=forward --device=cuda 2>&1 >/dev/null); rc=$?
[ "$rc" = 2 ] || fail "--device=cuda without CUDA exited $rc"
grep -q "sees no CUDA device" <<<"$err" || fail "--device=cuda message: $err"

err=$("$bench" --suite=forward --dtype=float16 2>&1 >/dev/null); rc=$?
[ "$rc" = 2 ] || fail "--dtype=float16 on CPU exited $rc"
grep -q "float16 needs --device=cuda" <<<"$err" || fail "--dtype=float16 message: $err"

err=$("$bench" --dtype=float64 2>&1 >/dev/null); rc=$?
[ "$rc" = 2 ] || fail "--dtype=float64 exited $rc"
grep -q 'mambabev-bench: --dtype: expected float32, float16 or bfloat16, got "float64"' <<<"$err" ||
  fail "--dtype=float64 message: $err"

err=$("$bench" --threads=2 --threads=3 2>&1 >/dev/null); rc=$?
[ "$rc" = 2 ] || fail "a repeated --threads exited $rc"
grep -q "mambabev-bench: --threads given twice" <<<"$err" || fail "repeated flag message: $err"

err=$("$bench" --colour=red 2>&1 >/dev/null); rc=$?
[ "$rc" = 2 ] || fail "--colour exited $rc"
grep -q "mambabev-bench: unknown flag --colour" <<<"$err" || fail "unknown flag message: $err"

out=$("$bench" --help) || fail "--help exited $?"
grep -q '^usage:$' <<<"$out" && grep -q '^  --dtype: .* (default float32)$' <<<"$out" ||
  fail "--help: $out"
echo "mambabev-bench flags: ok"

#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# The test suite under sanitizers, built with clang into its own tree (docs/testing.md):
#
#   scripts/sanitize.sh address   ASan + UBSan (build-asan): every unit-test module, the C ABI
#                                 tests, the CLI tests, and a short run of every fuzz target
#                                 (tests/fuzz). Leaks are errors; any UB report aborts the test.
#   scripts/sanitize.sh thread    TSan (build-tsan): the concurrent-query test (8 threads on one
#                                 scene through the C ABI and the C++ API).
#
# Not run here: `acceptance` (a quality target that trains for minutes), `package`
# (installs and rebuilds outside the tree) and `python` (a sanitized liblangsvr.so needs the
# sanitizer runtime preloaded into python3). The Release tree (scripts/run_tests.sh) runs those.
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:?usage: scripts/sanitize.sh address|thread}
jobs=$(nproc 2>/dev/null || echo 2)
command -v clang++ >/dev/null || { echo "sanitize: clang++ not found: run scripts/setup.sh as root" >&2; exit 1; }

# -O1: fast enough to run the suite, little enough optimisation that reports point at real lines.
common=(-DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo
        "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1" "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O1 -g1"
        -DLANGSVR_WITH_CUDA=OFF -DLANGSVR_BUILD_BENCH=OFF -DLANGSVR_BUILD_EXAMPLES=OFF -DLANGSVR_BUILD_TESTS=ON)

case "$mode" in
  address)
    cmake -S . -B build-asan "${common[@]}" -DLANGSVR_SANITIZE=address,undefined -DLANGSVR_FUZZ=ON \
      -DLANGSVR_FUZZ_COVERAGE=OFF -DLANGSVR_FUZZ_CI_SECONDS=5 -DLANGSVR_TEST_MODULES=all -DLANGSVR_SKIP_TEST_MODULES=acceptance
    cmake --build build-asan -j "$jobs"
    export ASAN_OPTIONS=detect_leaks=1:abort_on_error=0:strict_string_checks=1:detect_stack_use_after_return=1
    export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
    export LANGSVR_CLI="$PWD/build-asan/tools/langsvr"
    cd build-asan
    ctest --output-on-failure --timeout 1200 -j "$jobs" -E '^(acceptance|package|python|viewer_e2e)$'
    ;;
  thread)
    cmake -S . -B build-tsan "${common[@]}" -DLANGSVR_SANITIZE=thread "-DLANGSVR_TEST_MODULES=concurrency"
    cmake --build build-tsan -j "$jobs" --target test_concurrency
    export TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1
    cd build-tsan
    ctest --output-on-failure --timeout 1200 -R '^concurrency$'
    ;;
  *)
    echo "usage: scripts/sanitize.sh address|thread" >&2
    exit 2
    ;;
esac

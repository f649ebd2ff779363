#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Everything from a fresh clone: install dependencies, build, run the whole test suite (CI runs
# this through .ci/run). Three builds (docs/testing.md):
#   1. Release (build/): the end-to-end reconstruction target and the language module (whose
#      default-size autoencoder training is too slow instrumented), the C ABI, the Python
#      binding, the installed package and the viewer in headless Chromium; the tools,
#      benchmarks and examples are compiled.
#   2. ASan + UBSan (build-asan/, scripts/sanitize.sh address): every other test module, the
#      C ABI tests again, and a short run of every fuzz target.
#   3. TSan (build-tsan/, scripts/sanitize.sh thread): the concurrent-query test.
# `scripts/run_tests.sh --release-only` runs stage 1 with every test module instead (what a
# developer without clang wants).
set -euo pipefail
cd "$(dirname "$0")/.."
release_only=0
[ "${1:-}" = "--release-only" ] && release_only=1

scripts/setup.sh --tests
start=$(date +%s)
if [ $release_only = 1 ]; then
  scripts/build.sh -DLANGSVR_BUILD_TESTS=ON -DLANGSVR_TEST_MODULES=all
else
  scripts/build.sh -DLANGSVR_BUILD_TESTS=ON "-DLANGSVR_TEST_MODULES=acceptance;language"
fi
(
  export LANGSVR_CLI="$PWD/build/tools/langsvr"
  cd build
  ctest --output-on-failure --timeout 900 -j "$(nproc 2>/dev/null || echo 2)"
)
echo "run_tests: Release stage done in $(( $(date +%s) - start )) s"
[ $release_only = 1 ] && exit 0

scripts/sanitize.sh address
echo "run_tests: Release + ASan/UBSan stages done in $(( $(date +%s) - start )) s"
scripts/sanitize.sh thread
echo "run_tests: all stages done in $(( $(date +%s) - start )) s"

#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Everything from a fresh clone: install dependencies, build, run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh -DLANGSVR_BUILD_TESTS=ON
export LANGSVR_CLI="$PWD/build/tools/langsvr"
cd build
ctest --output-on-failure --timeout 900 -j "$(nproc 2>/dev/null || echo 2)"

#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Everything from a fresh clone: install dependencies, build, then run the main job on the
# built-in procedural room (`langsvr demo`): train RGB + language, save and reload scene.lsvr,
# render novel views, answer two text queries in 2D and 3D, print PSNR, mIoU and localization.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh
build/tools/langsvr demo --out "${1:-out/demo}"

#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Everything from a fresh clone: install dependencies, build, then train the built-in procedural
# room (24 views at 128x128), render the held-out views and report their PSNR/SSIM.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh
out=${1:-out/synth}
build/tools/langsvr train --data synth --iterations "${LANGSVR_DEMO_ITERATIONS:-1500}" --out "$out"
build/tools/langsvr info --scene "$out/scene.ckpt"
build/tools/langsvr render --scene "$out/scene.ckpt" --data synth --out "$out/renders" --channels rgb,depth,normal,alpha

#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Installs langsvr's build dependencies from Debian's packages when they are missing.
# Run as root (or with sudo) on a fresh Debian 12 machine; as another user it only reports.
set -euo pipefail

# clang and libclang-rt-14-dev (the sanitizer and libFuzzer runtimes) build the sanitized test trees and
# the fuzz targets (scripts/sanitize.sh, scripts/fuzz.sh).
packages=(cmake g++ make pkg-config libeigen3-dev libfmt-dev nlohmann-json3-dev libopenexr-dev libimath-dev
          libtinygltf-dev libstb-dev doctest-dev zlib1g-dev python3 python3-numpy clang libclang-rt-14-dev)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all build dependencies are installed"
  exit 0
fi

echo "setup: missing Debian packages: ${missing[*]}"
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO=sudo; else
    echo "setup: run as root to install them: apt-get install ${missing[*]}" >&2
    exit 1
  fi
else
  SUDO=
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
echo "setup: installed ${missing[*]}"

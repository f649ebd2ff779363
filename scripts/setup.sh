#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Installs langsvr's build dependencies from Debian's packages when they are missing.
# Run as root (or with sudo) on a fresh Debian 12 machine; as another user it only reports.
#   scripts/setup.sh           the build dependencies
#   scripts/setup.sh --tests   also what the test suite alone needs: Debian's chromium and
#                              tests/e2e's npm packages (playwright-core), for the viewer's
#                              end-to-end test (scripts/run_tests.sh passes it)
set -euo pipefail
cd "$(dirname "$0")/.."
with_tests=0
[ "${1:-}" = "--tests" ] && with_tests=1

# clang and libclang-rt-14-dev (the sanitizer and libFuzzer runtimes) build the sanitized test trees and
# the fuzz targets (scripts/sanitize.sh, scripts/fuzz.sh).
packages=(cmake g++ make pkg-config libeigen3-dev libfmt-dev nlohmann-json3-dev libopenexr-dev libimath-dev
          libtinygltf-dev libstb-dev libcpp-httplib-dev doctest-dev zlib1g-dev python3 python3-numpy clang libclang-rt-14-dev)

if [ $with_tests = 1 ]; then
  packages+=(chromium)
  # playwright-core needs Node.js 20 or newer; Debian 12's own nodejs is 18, so a machine
  # without node gets it only as a last resort.
  command -v node >/dev/null 2>&1 || packages+=(nodejs npm)
fi

# npm packages of the end-to-end test, from tests/e2e/package-lock.json.
install_e2e_packages() {
  [ $with_tests = 1 ] || return 0
  if [ -f tests/e2e/node_modules/playwright-core/package.json ]; then return 0; fi
  echo "setup: installing tests/e2e's npm packages (npm ci)"
  (cd tests/e2e && npm ci --no-audit --no-fund)
}

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all build dependencies are installed"
  install_e2e_packages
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
install_e2e_packages

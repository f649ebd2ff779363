#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Installs langsvr's build dependencies from Debian's packages when they are missing.
# Run as root (or with sudo) on a fresh Debian 12 machine; as another user it only reports.
#   scripts/setup.sh           the build dependencies
#   scripts/setup.sh --tests   also, where it can, what the viewer's end-to-end test needs:
#                              Debian's chromium and tests/e2e's npm packages (playwright-core,
#                              which needs Node.js 20 or newer). Best effort: without them that
#                              one test is skipped with the reason (scripts/run_tests.sh passes it)
set -euo pipefail
cd "$(dirname "$0")/.."
with_tests=0
[ "${1:-}" = "--tests" ] && with_tests=1
export DEBIAN_FRONTEND=noninteractive

# clang and libclang-rt-14-dev (the sanitizer and libFuzzer runtimes) build the sanitized test trees and
# the fuzz targets (scripts/sanitize.sh, scripts/fuzz.sh).
packages=(cmake g++ make pkg-config libeigen3-dev libfmt-dev nlohmann-json3-dev libopenexr-dev libimath-dev
          libtinygltf-dev libstb-dev libcpp-httplib-dev doctest-dev zlib1g-dev python3 python3-numpy clang libclang-rt-14-dev)

# The end-to-end test's extras, best effort: a failure here only makes that test skip.
install_e2e_extras() {
  [ $with_tests = 1 ] || return 0
  if ! dpkg-query -W -f='${Status}' chromium 2>/dev/null | grep -q "install ok installed"; then
    if [ "$(id -u)" -eq 0 ] || command -v sudo >/dev/null 2>&1; then
      echo "setup: installing chromium for the viewer's end-to-end test"
      { ${SUDO:-} apt-get install -y -q --no-install-recommends chromium ||
        { ${SUDO:-} apt-get update -q && ${SUDO:-} apt-get install -y -q --no-install-recommends chromium; }; } ||
        echo "setup: warning: chromium could not be installed; the viewer's end-to-end test will be skipped" >&2
    else
      echo "setup: warning: chromium is missing (apt-get install chromium as root); the end-to-end test will be skipped" >&2
    fi
  fi
  # playwright-core needs Node.js 20 or newer (Debian 12's own nodejs is 18).
  local major
  major=$(node -p 'process.versions.node.split(".")[0]' 2>/dev/null || echo 0)
  if [ "$major" -lt 20 ] || ! command -v npm >/dev/null 2>&1; then
    echo "setup: warning: Node.js >= 20 with npm is needed for the viewer's end-to-end test (found ${major}); it will be skipped" >&2
    return 0
  fi
  # Reinstalled when the lockfile is newer than what it installed.
  if [ tests/e2e/node_modules/.package-lock.json -nt tests/e2e/package-lock.json ]; then return 0; fi
  echo "setup: installing tests/e2e's npm packages (npm ci)"
  (cd tests/e2e && npm ci --no-audit --no-fund) ||
    echo "setup: warning: npm ci failed in tests/e2e; the viewer's end-to-end test will be skipped" >&2
}

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1; then SUDO=sudo; else SUDO=; fi

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all build dependencies are installed"
  install_e2e_extras
  exit 0
fi

echo "setup: missing Debian packages: ${missing[*]}"
if [ "$(id -u)" -ne 0 ] && [ -z "$SUDO" ]; then
  echo "setup: run as root to install them: apt-get install ${missing[*]}" >&2
  exit 1
fi
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
echo "setup: installed ${missing[*]}"
install_e2e_extras

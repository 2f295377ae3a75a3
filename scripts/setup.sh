#!/usr/bin/env bash
# All set-up in one idempotent step: install the Debian packages, configure and build.
# The executable lands at build/bin/drystone. Safe to run again; rebuilds only what changed.
#   DRYSTONE_BUILD_DIR   build directory (default: build)
#   DRYSTONE_BUILD_TYPE  CMake build type (default: RelWithDebInfo)
#   DRYSTONE_SANITIZE    ON to build with ASan/UBSan
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "$(id -u)" -eq 0 ]; then
  bash scripts/install-deps.sh
else
  echo "setup.sh: not root; skipping package installation (run scripts/install-deps.sh as root)" >&2
fi

build_dir="${DRYSTONE_BUILD_DIR:-build}"
generator=()
command -v ninja >/dev/null 2>&1 && generator=(-G Ninja)
if [ ! -f "$build_dir/CMakeCache.txt" ]; then
  cmake -S . -B "$build_dir" "${generator[@]}" \
    -DCMAKE_BUILD_TYPE="${DRYSTONE_BUILD_TYPE:-RelWithDebInfo}" \
    -DDRYSTONE_SANITIZE="${DRYSTONE_SANITIZE:-OFF}"
fi
# Two cores on the reference machine; PCL translation units need about 1 GB each.
cmake --build "$build_dir" -j "${DRYSTONE_JOBS:-2}"

#!/usr/bin/env bash
# Configures and builds h3dkit (release) into build/release. Extra arguments go to `cmake --build`.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${H3D_BUILD_DIR:-build/release}
# Configured unless a configuration completed before (a failed one, e.g. before setup.sh installed
# the packages, leaves a CMakeCache.txt but no Makefile: it is configured again).
if [ ! -f "$BUILD/CMakeCache.txt" ] || [ ! -f "$BUILD/Makefile" ]; then
  cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release ${H3D_CMAKE_ARGS:-} >/dev/null
fi
cmake --build "$BUILD" -j"$(nproc)" "$@"

#!/usr/bin/env bash
# The whole test suite: install, build (release, all tests), run; then a sanitizer build
# (AddressSanitizer + UBSan) of the core modules and their tests, run too.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
JOBS=$(nproc)

echo "== release build and tests" >&2
bash scripts/build.sh
ctest --test-dir build/release --output-on-failure -j"$JOBS"

echo "== sanitizer build (address, undefined) of the core, and its tests" >&2
# -O1 -g1 (line tables: the sanitizers' reports still name file and line): half the compile time
# of -O2 -g on a cold machine (converters/src/import_job.cpp: 19 s against 42 s).
if [ ! -f build/asan/CMakeCache.txt ] || [ ! -f build/asan/Makefile ]; then
  cmake -S . -B build/asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DH3D_CORE_ONLY=ON -DH3D_BUILD_BENCH=OFF \
    -DH3D_SANITIZE=address,undefined "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" >/dev/null
fi
cmake --build build/asan -j"$JOBS"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
  ctest --test-dir build/asan --output-on-failure -j"$JOBS"
echo "== all tests passed" >&2

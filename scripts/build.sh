#!/usr/bin/env bash
# Configures and builds panoloc. Environment:
#   PANOLOC_BUILD_DIR   build directory (default: build)
#   PANOLOC_BUILD_TYPE  CMake build type (default: Release)
#   PANOLOC_SANITIZE    ON to build with ASan + UBSan (default: OFF)
#   PANOLOC_JOBS        parallel jobs (default: number of cores)
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir=${PANOLOC_BUILD_DIR:-build}
cmake -S . -B "$build_dir" -G Ninja \
  -DCMAKE_BUILD_TYPE="${PANOLOC_BUILD_TYPE:-Release}" \
  -DPANOLOC_SANITIZE="${PANOLOC_SANITIZE:-OFF}"
cmake --build "$build_dir" -j "${PANOLOC_JOBS:-$(nproc)}"

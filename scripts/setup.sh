#!/usr/bin/env bash
# Installs (only what is missing) and builds. Used by scripts/demo.sh and scripts/test.sh.
#   scripts/setup.sh [--tests]    -> build/ with the rayfusion binary (and the tests with --tests)
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(build-essential cmake ninja-build ccache git pkg-config
          libtorch-dev libopenblas0-pthread libopencv-dev libyaml-cpp-dev libspdlog-dev libfmt-dev
          libgtest-dev libcli11-dev nlohmann-json3-dev libgloo-dev libdnnl-dev
          libopen3d-dev python3-torch python3-matplotlib python3-opencv  # optional features (TSDF metrics, TorchScript check, report figures, the Python example) that the tests exercise
          iproute2)  # `ip netns`: the two-host training test's network namespaces

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "[setup] installing: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# OpenBLAS must be the BLAS alternative (20x faster matmul than the reference BLAS).
blas_target=$(readlink -f /usr/lib/x86_64-linux-gnu/libblas.so.3 2>/dev/null || true)
case "$blas_target" in
  *openblas*) ;;
  *) echo "[setup] warning: libblas.so.3 -> ${blas_target:-none}, not OpenBLAS; matmuls will be slow" ;;
esac

# Tests stay on once a build tree has them, so test.sh and demo.sh share one tree and never reconfigure
# each other's builds.
WANT_TESTS=OFF
[ "${1:-}" = "--tests" ] && WANT_TESTS=ON
JOBS=${RAYFUSION_BUILD_JOBS:-$(nproc)}
HAVE_TESTS=$(grep -s "^RAYFUSION_BUILD_TESTS:BOOL=" build/CMakeCache.txt | cut -d= -f2 || true)
if [ ! -f build/build.ninja ] || { [ "$WANT_TESTS" = ON ] && [ "$HAVE_TESTS" != ON ]; }; then
  BUILD_TESTS=$WANT_TESTS
  [ "$HAVE_TESTS" = ON ] && BUILD_TESTS=ON
  cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DRAYFUSION_BUILD_TESTS=$BUILD_TESTS
fi
cmake --build build -j "$JOBS"

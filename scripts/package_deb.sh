#!/usr/bin/env bash
# Builds build/ and packs it as a Debian package: build/rayfusion_<version>_amd64.deb (the binary,
# librayfusion.so, the public headers, the CMake and pkg-config files and the configs, under /usr; Depends:
# from dpkg-shlibdeps). Install it with `sudo apt-get install ./build/rayfusion_*.deb`.
#   scripts/package_deb.sh            (RAYFUSION_BUILD_JOBS: build jobs, default nproc)
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
(cd build && cpack -G DEB)
ls -l build/rayfusion_*.deb
dpkg-deb --field build/rayfusion_*.deb Package Version Architecture Depends

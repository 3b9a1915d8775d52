#!/usr/bin/env bash
# The README's test command: installs what is missing, builds with tests, runs every test with ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --tests
cd build
ctest --output-on-failure -j "${RAYFUSION_TEST_JOBS:-2}" --timeout 600 "$@"

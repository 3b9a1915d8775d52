#!/usr/bin/env bash
# The README's main command: installs what is missing, builds, and runs the main job on the built-in
# default data. Until training and evaluation land, the main job prints the resolved config and the
# machine setup.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
build/rayfusion info --config configs/synthetic.yaml "$@"

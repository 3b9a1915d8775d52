#!/usr/bin/env bash
# The one source of the project's figures (scripts/results.py):
#   scripts/results.sh collect NAME RUN_DIR|FILE.json --table T --row LABEL --command "CMD" [--train-command "CMD"]
#                      [--note TEXT] [--commit C] [--date YYYY-MM-DD] [--no-bands] [--root DIR]
#       copies RUN_DIR/metrics.json (or a bench JSON) into docs/results/runs/NAME.json with its commit, date,
#       command, table and row; the same NAME again replaces it (the row keeps its place)
#   scripts/results.sh render [--root DIR]
#       rewrites docs/results.md and the README's block between <!-- results:begin --> and <!-- results:end -->
# --root works on a copy of the repository (the test, scripts/results_test.sh, does).
set -euo pipefail
exec /usr/bin/python3 "$(dirname "$0")/results.py" "$@"

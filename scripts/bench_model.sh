#!/usr/bin/env bash
# Benchmarks every model variant at 240x320 and 384x512, one process per run (peak RSS is per process),
# and prints one table. Usage: scripts/bench_model.sh [BUILD_DIR] [THREADS] [FRAMES]
set -euo pipefail
BUILD_DIR=${1:-build}
THREADS=${2:-2}
FRAMES=${3:-3}
BIN="$BUILD_DIR/apps/rayfusion_bench_model"
[[ -x "$BIN" ]] || BIN="$BUILD_DIR/rayfusion_bench_model"
[[ -x "$BIN" ]] || { echo "bench_model.sh: no rayfusion_bench_model under $BUILD_DIR (build target rayfusion_bench_model)" >&2; exit 1; }
VARIANTS="rayfusion rayfusion_no_spn rayfusion_single_view rayfusion_no_fusion rayfusion_convgru"
printf "%-24s %-9s %8s %12s %14s %12s\n" variant size threads params median_ms peak_rss_mib
for v in $VARIANTS; do
  for size in 240x320 384x512; do
    h=${size%x*}; w=${size#*x}
    json=$("$BIN" --variant "$v" --height "$h" --width "$w" --frames "$FRAMES" --threads "$THREADS" --json)
    python3 - "$json" "$size" <<'PY'
import json, sys
r = json.loads(sys.argv[1])
print("%-24s %-9s %8d %12d %14.1f %12.1f" % (r["variant"], sys.argv[2], r["threads"], r["parameters"], r["median_ms"], r["peak_rss_mib"]))
PY
  done
done
echo
"$BIN" --attention-memory --threads "$THREADS"

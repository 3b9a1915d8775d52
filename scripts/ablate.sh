#!/usr/bin/env bash
# Ablations under one protocol: every row trains from scratch for the same number of steps with its
# overrides, then is evaluated on the held-out test frames (fused and single-view refined depth, and the
# fused coarse regression D_t); nearest-neighbour fill of the same sparse points is the reference row.
#
#   scripts/ablate.sh --config configs/hololens_half.yaml --steps 600 --jobs 2 --output out/ablate \
#       baseline= metres=model.cost_volume.encoder_depth_input=metres \
#       "metres_plain=model.cost_volume.encoder_depth_input=metres model.spn.guidance=plain"
#
# Each row is NAME=OVERRIDES (space-separated key=value, may be empty). --jobs N runs N rows at a time, each
# with system.threads = cores / N. A finished row (its eval folders exist) is not run again. Writes
# OUTPUT/table.md and OUTPUT/table.csv (MAE / RMSE / iMAE / iRMSE, training seconds).
set -euo pipefail
cd "$(dirname "$0")/.."

CONFIG="" STEPS=600 JOBS=1 OUT=out/ablate
ROWS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --config) CONFIG=$2; shift 2 ;;
    --steps) STEPS=$2; shift 2 ;;
    --jobs) JOBS=$2; shift 2 ;;
    --output) OUT=$2; shift 2 ;;
    -h|--help) sed -n 2,13p "$0"; exit 0 ;;
    *=*) ROWS+=("$1"); shift ;;
    *) echo "ablate.sh: unexpected argument '$1' (rows are NAME=OVERRIDES)" >&2; exit 2 ;;
  esac
done
[ -n "$CONFIG" ] || { echo "ablate.sh: --config is required" >&2; exit 2; }
[ ${#ROWS[@]} -gt 0 ] || { echo "ablate.sh: no rows given (NAME=OVERRIDES ...)" >&2; exit 2; }
RF=build/rayfusion
[ -x $RF ] || { echo "ablate.sh: $RF is missing: run scripts/setup.sh first" >&2; exit 1; }
THREADS=$(( $(nproc) / JOBS )); [ "$THREADS" -ge 1 ] || THREADS=1
mkdir -p "$OUT"

run_row() {
  local name=$1 overrides=$2 dir=$OUT/$1
  [ -f "$dir/eval_coarse/metrics.json" ] && return 0
  mkdir -p "$dir"
  local start=$SECONDS
  # shellcheck disable=SC2086
  if [ -f "$dir/run/checkpoints/last.pt" ]; then
    $RF train --resume "$dir/run" train.max_steps=$STEPS system.threads=$THREADS > "$dir/train.log" 2>&1
  else
    $RF train --config "$CONFIG" --output "$dir/run" train.max_steps=$STEPS train.val_every_steps=0 \
      system.threads=$THREADS $overrides > "$dir/train.log" 2>&1
  fi
  echo $((SECONDS - start)) > "$dir/train_seconds"
  local ckpt=$dir/run/checkpoints/last.pt cfg=$dir/run/config.yaml
  $RF eval --config "$cfg" --checkpoint "$ckpt" --output "$dir/eval_fused" system.threads=$THREADS > "$dir/eval.log" 2>&1
  $RF eval --config "$cfg" --checkpoint "$ckpt" --single-view --output "$dir/eval_single" system.threads=$THREADS >> "$dir/eval.log" 2>&1
  $RF eval --config "$cfg" --checkpoint "$ckpt" --output "$dir/eval_coarse" eval.output=coarse system.threads=$THREADS >> "$dir/eval.log" 2>&1
  echo "[ablate] $name done ($(cat "$dir/train_seconds") s of training)"
}

[ -f "$OUT/nearest/metrics.json" ] || $RF eval --config "$CONFIG" --baseline nearest --output "$OUT/nearest" > "$OUT/nearest.log" 2>&1

running=0
for row in "${ROWS[@]}"; do
  run_row "${row%%=*}" "${row#*=}" &
  running=$((running + 1))
  if [ "$running" -ge "$JOBS" ]; then wait -n || true; running=$((running - 1)); fi
done
wait || true

metric() { python3 -c "import json,sys; m=json.load(open(sys.argv[1])); print('%.4f %.4f %.4f %.4f' % (m['mae'], m['rmse'], m['imae'], m['irmse']))" "$1" 2>/dev/null || echo "- - - -"; }
{
  echo "| row | overrides | fused MAE | fused RMSE | fused iMAE | fused iRMSE | single-view MAE | single-view iMAE | coarse MAE | train s |"
  echo "|---|---|---|---|---|---|---|---|---|---|"
  read -r a b c d <<< "$(metric "$OUT/nearest/metrics.json")"
  echo "| nearest fill | | $a | $b | $c | $d | | | | |"
  for row in "${ROWS[@]}"; do
    name=${row%%=*}; dir=$OUT/$name
    read -r fa fb fc fd <<< "$(metric "$dir/eval_fused/metrics.json")"
    read -r sa sb sc sd <<< "$(metric "$dir/eval_single/metrics.json")"
    read -r ca cb cc cd <<< "$(metric "$dir/eval_coarse/metrics.json")"
    echo "| $name | \`${row#*=}\` | $fa | $fb | $fc | $fd | $sa | $sc | $ca | $(cat "$dir/train_seconds" 2>/dev/null || echo -) |"
  done
} > "$OUT/table.md"
cat "$OUT/table.md"

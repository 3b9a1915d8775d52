#!/usr/bin/env bash
# The README's main command. On a fresh Debian 12 machine with no data: installs what is missing, builds,
# renders the built-in synthetic RGB-D videos (train / val / held-out test scenes), trains RayFusion from
# scratch on the CPU for a bounded time, evaluates on the held-out scenes and prints one table:
# nearest-neighbour fill, IP-Basic interpolation, RayFusion single-view, RayFusion with fusion.
#
#   scripts/demo.sh            about 10 minutes of training
#   scripts/demo.sh --quick    about 2 minutes of training: a smoke run (too few steps to beat nearest fill)
#   scripts/demo.sh --retrain  discard a previous demo run and train again
#   scripts/demo.sh --real     the same on the real HoloLens 2 walk in ../shared/data (configs/hololens.yaml, the
#                              real-data recipe): trains 30 minutes on frames 0-139 at 270x180, evaluates on the
#                              held-out frames 150-199
# Output: out/demo/ (out/real/ with --real): run folder, eval folders, report/table.md + table.json + images.
set -euo pipefail
cd "$(dirname "$0")/.."

TRAIN_SECONDS=""
RETRAIN=0
REAL=0
for arg in "$@"; do
  case "$arg" in
    --quick) TRAIN_SECONDS=120 ;;
    --retrain) RETRAIN=1 ;;
    --real) REAL=1 ;;
    *) echo "usage: scripts/demo.sh [--quick] [--retrain] [--real]" >&2; exit 2 ;;
  esac
done

# Real data needs the recipe's 30 minutes (README "Real data"); the synthetic rooms 10.
[ -n "$TRAIN_SECONDS" ] || { if [ "$REAL" = 1 ]; then TRAIN_SECONDS=1800; else TRAIN_SECONDS=600; fi; }
scripts/setup.sh
RF=build/rayfusion
CONFIG=configs/synthetic.yaml
OUT=out/demo
DATA=data/synthetic
if [ "$REAL" = 1 ]; then
  CONFIG=configs/hololens.yaml
  OUT=out/real
  [ -d ../shared/data/scannet/scans/hololens_000 ] || {
    echo "demo.sh --real: ../shared/data/scannet/scans/hololens_000 is missing (the real sample lives beside the repository)" >&2
    exit 1
  }
  echo "== 1/4 real data: ../shared/data/scannet (HoloLens 2 walk, 200 frames, 540x360)"
else
  echo "== 1/4 synthetic RGB-D videos -> $DATA"
  $RF generate --config $CONFIG --output $DATA
fi

if [ "$RETRAIN" = 1 ]; then rm -rf "$OUT"; fi
echo "== 2/4 training RayFusion for ${TRAIN_SECONDS}s on the CPU -> $OUT/run"
if [ -f "$OUT/run/checkpoints/last.pt" ]; then
  echo "   (a previous demo run exists: continuing it; --retrain starts over)"
  $RF train --resume $OUT/run train.max_time_s=$TRAIN_SECONDS
else
  $RF train --config $CONFIG --output $OUT/run train.max_time_s=$TRAIN_SECONDS
fi
CKPT=$OUT/run/checkpoints/best.pt
[ -f "$CKPT" ] || CKPT=$OUT/run/checkpoints/last.pt

echo "== 3/4 evaluating on the held-out test frames"
$RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest > /dev/null
$RF eval --config $CONFIG --baseline ip_basic --output $OUT/eval_ip_basic > /dev/null
$RF eval --config $CONFIG --checkpoint "$CKPT" --single-view --output $OUT/eval_single_view --save-images 4 > /dev/null
$RF eval --config $CONFIG --checkpoint "$CKPT" --output $OUT/eval_fusion --save-images 4 > /dev/null

echo "== 4/4 report -> $OUT/report"
$RF report $OUT/eval_nearest $OUT/eval_ip_basic $OUT/eval_single_view $OUT/eval_fusion \
  --output $OUT/report --training-log $OUT/run/log.jsonl --images $OUT/eval_single_view/images $OUT/eval_fusion/images

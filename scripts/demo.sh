#!/usr/bin/env bash
# The README's main command. On a fresh Debian 12 machine with no data: installs what is missing, builds,
# renders the built-in synthetic RGB-D videos (train / val / held-out test scenes), trains RayFusion from
# scratch on the CPU for a bounded time, evaluates on the held-out scenes and prints one table:
# nearest-neighbour fill, IP-Basic interpolation, RayFusion single-view, RayFusion with fusion.
#
#   scripts/demo.sh            about 10 minutes of training
#   scripts/demo.sh --quick    about 2 minutes of training: a smoke run (too few steps to beat nearest fill)
#   scripts/demo.sh --retrain  discard a previous demo run and train again
#   scripts/demo.sh --more M   train a previous demo run M minutes more, then evaluate again (a second call
#                              without it finishes an interrupted run's budget, or trains nothing more when
#                              it was done, and evaluates again)
#   scripts/demo.sh --real     the same on the real HoloLens 2 walk in ../shared/data (configs/hololens.yaml, the
#                              real-data recipe): trains 30 minutes on frames 0-139 at 270x180, evaluates on the
#                              held-out frames 150-199, then at a third and a tenth of its 300 points
#   scripts/demo.sh --kitti    the same on real KITTI LiDAR with ground truth in ../shared/data/kitti_gt
#                              (configs/kitti_real.yaml): trains 60 minutes on stems 5-35 of both cameras at
#                              621x188, evaluates on stems 36-45 (mm, 1/km, per distance band), then at 25 % and
#                              10 % of the LiDAR points
# Output: out/demo/ (out/real/ with --real, out/kitti/ with --kitti): run folder, eval folders,
# report/table.md + table.json + images (report_100pts/, report_30pts/ or report_25pct/, report_10pct/ for the
# thinner inputs).
set -euo pipefail
cd "$(dirname "$0")/.."

TRAIN_SECONDS=""
RETRAIN=0
REAL=0
KITTI=0
MORE_MINUTES=""
usage() { echo "usage: scripts/demo.sh [--quick] [--retrain | --more MINUTES] [--real | --kitti]" >&2; exit 2; }
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) TRAIN_SECONDS=120 ;;
    --retrain) RETRAIN=1 ;;
    --real) REAL=1 ;;
    --kitti) KITTI=1 ;;
    --more)
      [ $# -ge 2 ] && [[ "$2" =~ ^[0-9]+$ ]] && [ "$2" -gt 0 ] || { echo "demo.sh: --more needs whole minutes (> 0)" >&2; usage; }
      MORE_MINUTES=$2; shift ;;
    *) usage ;;
  esac
  shift
done
[ "$RETRAIN" = 1 ] && [ -n "$MORE_MINUTES" ] && { echo "demo.sh: --retrain starts over, --more continues: one or the other" >&2; exit 2; }
[ "$REAL" = 1 ] && [ "$KITTI" = 1 ] && { echo "demo.sh: --real and --kitti are two demos; run one at a time" >&2; exit 2; }

# Real data needs the recipe's 30 minutes (docs/history/real-data-ablations.md), KITTI its 60; the synthetic
# rooms 10.
[ -n "$TRAIN_SECONDS" ] || {
  if [ "$REAL" = 1 ]; then TRAIN_SECONDS=1800; elif [ "$KITTI" = 1 ]; then TRAIN_SECONDS=3600; else TRAIN_SECONDS=600; fi
}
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
elif [ "$KITTI" = 1 ]; then
  CONFIG=configs/kitti_real.yaml
  OUT=out/kitti
  [ -d ../shared/data/kitti_gt/train ] || {
    echo "demo.sh --kitti: ../shared/data/kitti_gt/train is missing (the real sample lives beside the repository)" >&2
    exit 1
  }
  echo "== 1/4 real KITTI: ../shared/data/kitti_gt (drive 0009, 41 frames per camera, LiDAR + ground truth)"
else
  echo "== 1/4 synthetic RGB-D videos -> $DATA"
  $RF generate --config $CONFIG --output $DATA
fi

if [ "$RETRAIN" = 1 ]; then rm -rf "$OUT"; fi
echo "== 2/4 training RayFusion for ${TRAIN_SECONDS}s on the CPU -> $OUT/run"
if [ -f "$OUT/run/checkpoints/last.pt" ] && [ -n "$MORE_MINUTES" ]; then
  echo "   (a previous demo run exists: training it $MORE_MINUTES minutes more)"
  $RF train --resume $OUT/run --more-seconds $((MORE_MINUTES * 60))
elif [ -f "$OUT/run/checkpoints/last.pt" ]; then
  echo "   (a previous demo run exists: finishing its ${TRAIN_SECONDS}s; --more M trains M minutes more, --retrain starts over)"
  $RF train --resume $OUT/run train.max_time_s=$TRAIN_SECONDS
else
  [ -z "$MORE_MINUTES" ] || echo "   (no previous demo run in $OUT: --more ignored, training from scratch)"
  $RF train --config $CONFIG --output $OUT/run train.max_time_s=$TRAIN_SECONDS
fi
CKPT=$OUT/run/checkpoints/best.pt
# KITTI validates on its evaluation frames (the sample has no third split): the last weights, not those
# that scored best on them, are what is evaluated.
[ "$KITTI" = 1 ] && CKPT=$OUT/run/checkpoints/last.pt
[ -f "$CKPT" ] || CKPT=$OUT/run/checkpoints/last.pt

# KITTI's model rows evaluate without NLSPN's reset to the raw LiDAR (docs/history/kitti.md: a single sweep holds
# see-through and noisy returns that the ground truth filters; re-imposing them spreads them).
MODEL_EVAL=()
[ "$KITTI" = 1 ] && MODEL_EVAL=(model.spn.reset_sparse=false)
# The baselines fill from each frame's own samples; where the recipe carries samples between frames
# (model.sample_accumulation), nearest and neighbour fill of the same carried samples are scored too
# (eval_*_carried*). Whether it carries is read from the resolved config (a _base_ may set it).
BASE_EVAL=(model.sample_accumulation.max_age_frames=0)
CARRIES=$($RF info --config $CONFIG --json 2>/dev/null | python3 -c \
  'import json,sys; print(int(json.load(sys.stdin)["config"]["model"]["sample_accumulation"]["max_age_frames"] > 0))')
echo "== 3/4 evaluating on the held-out test frames"
$RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest "${BASE_EVAL[@]}" > /dev/null
$RF eval --config $CONFIG --baseline ip_basic --output $OUT/eval_ip_basic "${BASE_EVAL[@]}" > /dev/null
$RF eval --config $CONFIG --baseline neighbours --output $OUT/eval_neighbours "${BASE_EVAL[@]}" > /dev/null
if [ "$CARRIES" = 1 ]; then
  $RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest_carried > /dev/null
  $RF eval --config $CONFIG --baseline neighbours --output $OUT/eval_neighbours_carried > /dev/null
fi
$RF eval --config $CONFIG --checkpoint "$CKPT" --single-view --output $OUT/eval_single_view --save-images 4 "${MODEL_EVAL[@]}" > /dev/null
$RF eval --config $CONFIG --checkpoint "$CKPT" --output $OUT/eval_fusion --save-images 4 "${MODEL_EVAL[@]}" > /dev/null

echo "== 4/4 report -> $OUT/report"
$RF report $OUT/eval_nearest $OUT/eval_ip_basic $OUT/eval_neighbours $OUT/eval_single_view $OUT/eval_fusion \
  --output $OUT/report --training-log $OUT/run/log.jsonl --images $OUT/eval_single_view/images $OUT/eval_fusion/images

# The same checkpoint on thinner inputs than it trained on: a third and a tenth of the walk's 300 points, a
# quarter and a tenth of KITTI's own LiDAR points.
if [ "$REAL" = 1 ] || [ "$KITTI" = 1 ]; then
  if [ "$REAL" = 1 ]; then
    THIN=("data.eval_sparse.policy=random_points data.eval_sparse.num_points=100" "data.eval_sparse.policy=random_points data.eval_sparse.num_points=30")
    NAMES=(100pts 30pts)
  else
    THIN=("data.eval_sparse.keep_share=0.25" "data.eval_sparse.keep_share=0.1")
    NAMES=(25pct 10pct)
  fi
  echo "== 5/5 sparsity: ${NAMES[*]}"
  for i in 0 1; do
    # shellcheck disable=SC2086  # each THIN entry is a list of KEY=VALUE overrides
    $RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest_${NAMES[$i]} ${THIN[$i]} "${BASE_EVAL[@]}" > /dev/null
    # shellcheck disable=SC2086
    $RF eval --config $CONFIG --baseline neighbours --output $OUT/eval_neighbours_${NAMES[$i]} ${THIN[$i]} "${BASE_EVAL[@]}" > /dev/null
    if [ "$CARRIES" = 1 ]; then
      # shellcheck disable=SC2086
      $RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest_carried_${NAMES[$i]} ${THIN[$i]} > /dev/null
      # shellcheck disable=SC2086
      $RF eval --config $CONFIG --baseline neighbours --output $OUT/eval_neighbours_carried_${NAMES[$i]} ${THIN[$i]} > /dev/null
    fi
    # shellcheck disable=SC2086
    $RF eval --config $CONFIG --checkpoint "$CKPT" --single-view --output $OUT/eval_single_view_${NAMES[$i]} ${THIN[$i]} "${MODEL_EVAL[@]}" > /dev/null
    # shellcheck disable=SC2086
    $RF eval --config $CONFIG --checkpoint "$CKPT" --output $OUT/eval_fusion_${NAMES[$i]} ${THIN[$i]} "${MODEL_EVAL[@]}" > /dev/null
    # One report per density: the report pairs "NAME" with "NAME (single-view)" by name.
    $RF report $OUT/eval_nearest_${NAMES[$i]} $OUT/eval_neighbours_${NAMES[$i]} $OUT/eval_single_view_${NAMES[$i]} $OUT/eval_fusion_${NAMES[$i]} \
      --output $OUT/report_${NAMES[$i]}
  done
fi

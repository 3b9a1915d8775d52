#!/usr/bin/env bash
# Collects what scripts/demo.sh (or scripts/bench.sh) wrote under out/ into docs/results/runs/, under fixed
# names, with the exact commands demo.sh ran, then renders docs/results.md and the README's results block.
# Collecting again after a new run replaces the same names (each row keeps its place in its table).
#   scripts/results_collect_demo.sh [--synthetic | --real | --kitti | --bench | --soak | --sizes] [--commit C] [--no-bands] [--note TEXT]
#                                 [--no-render]
#     --synthetic (default)  out/demo/eval_*                         -> table demo
#     --real                 out/real/eval_*[_100pts|_30pts]         -> table walk
#     --kitti                out/kitti/eval_*[_25pct|_10pct]         -> table kitti
#     --bench                out/bench/bench.json                    -> table speed
#     --soak                 out/soak/soak.csv                       -> table soak
#     --sizes                out/bench/cost_vs_size.jsonl            -> table cost_vs_size
#     --commit C             the commit whose code made the runs (default: HEAD now)
#     --no-bands             leave the distance bands out (eval folders written before bands were pooled)
#     --note TEXT            a note shown under the table for every row collected
set -euo pipefail
cd "$(dirname "$0")/.."

MODE=synthetic
COMMIT=()
BANDS=()
NOTE=()
RENDER=1
while [ $# -gt 0 ]; do
  case "$1" in
    --synthetic) MODE=synthetic ;;
    --real) MODE=real ;;
    --kitti) MODE=kitti ;;
    --bench) MODE=bench ;;
    --soak) MODE=soak ;;
    --sizes) MODE=sizes ;;
    --commit) [ $# -ge 2 ] || { echo "results_collect_demo.sh: --commit needs a value" >&2; exit 2; }; COMMIT=(--commit "$2"); shift ;;
    --no-bands) BANDS=(--no-bands) ;;
    --note) [ $# -ge 2 ] || { echo "results_collect_demo.sh: --note needs a value" >&2; exit 2; }; NOTE=(--note "$2"); shift ;;
    --no-render) RENDER=0 ;;
    *) echo "usage: scripts/results_collect_demo.sh [--synthetic | --real | --kitti | --bench | --soak | --sizes] [--commit C] [--no-bands] [--note TEXT] [--no-render]" >&2; exit 2 ;;
  esac
  shift
done

RF=build/rayfusion
collect() {  # collect NAME DIR TABLE ROW COMMAND [TRAIN_COMMAND]
  local extra=()
  [ -n "${6:-}" ] && extra=(--train-command "$6")
  scripts/results.sh collect "$1" "$2" --table "$3" --row "$4" --command "$5" ${extra[@]+"${extra[@]}"} \
    ${COMMIT[@]+"${COMMIT[@]}"} ${BANDS[@]+"${BANDS[@]}"} ${NOTE[@]+"${NOTE[@]}"}
}

if [ "$MODE" = bench ]; then
  scripts/results.sh collect speed_bench out/bench/bench.json --table speed --row "scripts/bench.sh" \
    --command "scripts/bench.sh" ${COMMIT[@]+"${COMMIT[@]}"}
elif [ "$MODE" = sizes ]; then
  scripts/results.sh collect cost_vs_size out/bench/cost_vs_size.jsonl --table cost_vs_size \
    --row "scripts/bench.sh --sizes" --command "scripts/bench.sh --sizes" ${COMMIT[@]+"${COMMIT[@]}"}
elif [ "$MODE" = soak ]; then
  scripts/results.sh collect soak out/soak/soak.csv --table soak --row "scripts/soak.sh" \
    --command "scripts/soak.sh" ${COMMIT[@]+"${COMMIT[@]}"}
else
  case "$MODE" in
    synthetic) CONFIG=configs/synthetic.yaml; OUT=out/demo; TABLE=demo; PREFIX=demo; SECONDS_=600 ;;
    real) CONFIG=configs/hololens.yaml; OUT=out/real; TABLE=walk; PREFIX=walk; SECONDS_=1800 ;;
    kitti) CONFIG=configs/kitti_real.yaml; OUT=out/kitti; TABLE=kitti; PREFIX=kitti; SECONDS_=3600 ;;
  esac
  [ -f "$OUT/eval_fusion/metrics.json" ] || { echo "results_collect_demo.sh: $OUT/eval_fusion/metrics.json is missing: run scripts/demo.sh first (--real, --kitti: with that flag)" >&2; exit 1; }
  # The checkpoint demo.sh evaluates: best.pt (KITTI: last.pt), else last.pt.
  CKPT=$OUT/run/checkpoints/best.pt
  [ "$MODE" = kitti ] && CKPT=$OUT/run/checkpoints/last.pt
  [ -f "$CKPT" ] || CKPT=$OUT/run/checkpoints/last.pt
  MODEL_EVAL=""
  [ "$MODE" = kitti ] && MODEL_EVAL=" model.spn.reset_sparse=false"
  TRAIN="$RF train --config $CONFIG --output $OUT/run train.max_time_s=$SECONDS_"
  SUFFIX=""
  [ "$MODE" = real ] && SUFFIX=", 300 points"
  BASE=" model.sample_accumulation.max_age_frames=0"  # demo.sh: baselines fill from each frame's own samples
  collect "${PREFIX}_nearest" "$OUT/eval_nearest" "$TABLE" "nearest fill$SUFFIX" \
    "$RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest$BASE"
  collect "${PREFIX}_ip_basic" "$OUT/eval_ip_basic" "$TABLE" "IP-Basic$SUFFIX" \
    "$RF eval --config $CONFIG --baseline ip_basic --output $OUT/eval_ip_basic$BASE"
  # Folders written before the neighbour baseline (or without carried samples) are skipped, not errors.
  has() { [ -f "$OUT/$1/metrics.json" ]; }
  has eval_neighbours && collect "${PREFIX}_neighbours" "$OUT/eval_neighbours" "$TABLE" "neighbour fill$SUFFIX" \
    "$RF eval --config $CONFIG --baseline neighbours --output $OUT/eval_neighbours$BASE"
  has eval_nearest_carried && collect "${PREFIX}_nearest_carried" "$OUT/eval_nearest_carried" "$TABLE" \
    "nearest fill of the carried samples$SUFFIX" "$RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest_carried"
  has eval_neighbours_carried && collect "${PREFIX}_neighbours_carried" "$OUT/eval_neighbours_carried" "$TABLE" \
    "neighbour fill of the carried samples$SUFFIX" "$RF eval --config $CONFIG --baseline neighbours --output $OUT/eval_neighbours_carried"
  collect "${PREFIX}_single_view" "$OUT/eval_single_view" "$TABLE" "RayFusion single-view$SUFFIX" \
    "$RF eval --config $CONFIG --checkpoint $CKPT --single-view --output $OUT/eval_single_view --save-images 4$MODEL_EVAL" "$TRAIN"
  collect "${PREFIX}_fusion" "$OUT/eval_fusion" "$TABLE" "RayFusion fused$SUFFIX" \
    "$RF eval --config $CONFIG --checkpoint $CKPT --output $OUT/eval_fusion --save-images 4$MODEL_EVAL" "$TRAIN"
  if [ "$MODE" != synthetic ]; then
    if [ "$MODE" = real ]; then
      THIN=("data.eval_sparse.policy=random_points data.eval_sparse.num_points=100" "data.eval_sparse.policy=random_points data.eval_sparse.num_points=30")
      NAMES=(100pts 30pts); LABELS=(", 100 points" ", 30 points")
    else
      THIN=("data.eval_sparse.keep_share=0.25" "data.eval_sparse.keep_share=0.1")
      NAMES=(25pct 10pct); LABELS=(", 25 % of the LiDAR" ", 10 % of the LiDAR")
    fi
    for i in 0 1; do
      n=${NAMES[$i]}
      collect "${PREFIX}_nearest_$n" "$OUT/eval_nearest_$n" "$TABLE" "nearest fill${LABELS[$i]}" \
        "$RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest_$n ${THIN[$i]}$BASE"
      has "eval_neighbours_$n" && collect "${PREFIX}_neighbours_$n" "$OUT/eval_neighbours_$n" "$TABLE" \
        "neighbour fill${LABELS[$i]}" \
        "$RF eval --config $CONFIG --baseline neighbours --output $OUT/eval_neighbours_$n ${THIN[$i]}$BASE"
      has "eval_nearest_carried_$n" && collect "${PREFIX}_nearest_carried_$n" "$OUT/eval_nearest_carried_$n" "$TABLE" \
        "nearest fill of the carried samples${LABELS[$i]}" \
        "$RF eval --config $CONFIG --baseline nearest --output $OUT/eval_nearest_carried_$n ${THIN[$i]}"
      has "eval_neighbours_carried_$n" && collect "${PREFIX}_neighbours_carried_$n" "$OUT/eval_neighbours_carried_$n" "$TABLE" \
        "neighbour fill of the carried samples${LABELS[$i]}" \
        "$RF eval --config $CONFIG --baseline neighbours --output $OUT/eval_neighbours_carried_$n ${THIN[$i]}"
      collect "${PREFIX}_single_view_$n" "$OUT/eval_single_view_$n" "$TABLE" "RayFusion single-view${LABELS[$i]}" \
        "$RF eval --config $CONFIG --checkpoint $CKPT --single-view --output $OUT/eval_single_view_$n ${THIN[$i]}$MODEL_EVAL" "$TRAIN"
      collect "${PREFIX}_fusion_$n" "$OUT/eval_fusion_$n" "$TABLE" "RayFusion fused${LABELS[$i]}" \
        "$RF eval --config $CONFIG --checkpoint $CKPT --output $OUT/eval_fusion_$n ${THIN[$i]}$MODEL_EVAL" "$TRAIN"
    done
  fi
fi
[ "$RENDER" = 1 ] && scripts/results.sh render
exit 0

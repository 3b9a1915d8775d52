#!/usr/bin/env bash
# Soak benchmark (not a test): does memory stay flat over long runs?
#   1. 2,000 training steps on the synthetic config (batch 1), the resident memory logged every 100 steps
#      (log.jsonl "rss_mib"),
#   2. an evaluation over one generated 1,000-frame sequence (fused state carried the whole way), and
#   3. `rayfusion infer` over the same 1,000 frames laid out as a folder recording (depth pngs written),
# each process's resident and peak memory sampled from /proc every 2 s. Writes out/soak/*.csv and
# out/soak/soak.png and prints, per curve, the first and last values after warm-up (the first 20 %) and the
# least-squares slope in MiB per 1,000 steps or frames; a slope above 1 % of the RSS per 1,000 is flagged.
#   scripts/soak.sh [--steps N] [--frames N] [BUILD_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=2000 FRAMES=1000 BUILD_DIR=build
while [ $# -gt 0 ]; do
  case "$1" in
    --steps) STEPS=$2; shift 2 ;;
    --frames) FRAMES=$2; shift 2 ;;
    -h|--help) sed -n 2,11p "$0"; exit 0 ;;
    -*) echo "usage: scripts/soak.sh [--steps N] [--frames N] [BUILD_DIR]" >&2; exit 2 ;;
    *) BUILD_DIR=$1; shift ;;
  esac
done
RF=$BUILD_DIR/rayfusion
[ -x "$RF" ] || { echo "soak.sh: $RF is missing: run scripts/setup.sh first" >&2; exit 1; }
OUT=out/soak
rm -rf "$OUT"; mkdir -p "$OUT"

# Samples VmRSS / VmHWM (MiB) of PID every 2 s into CSV (seconds since start, rss_mib, peak_mib).
sample_memory() {
  local pid=$1 csv=$2 start=$SECONDS
  echo "seconds,rss_mib,peak_mib" > "$csv"
  while kill -0 "$pid" 2>/dev/null; do
    awk -v t=$((SECONDS - start)) '/^VmRSS/ {r=$2} /^VmHWM/ {h=$2} END {if (r) printf "%d,%.1f,%.1f\n", t, r/1024, h/1024}' \
      "/proc/$pid/status" >> "$csv" 2>/dev/null || true
    sleep 2
  done
}

run_sampled() {  # run_sampled NAME command...
  local name=$1; shift
  "$@" > "$OUT/$name.log" 2>&1 &
  local pid=$!
  sample_memory $pid "$OUT/${name}_memory.csv" &
  local sampler=$!
  local rc=0
  wait $pid || rc=$?
  wait $sampler || true
  [ $rc = 0 ] || { echo "soak.sh: $name failed (exit $rc); see $OUT/$name.log" >&2; tail -5 "$OUT/$name.log" >&2; exit 1; }
}

echo "== 1/3 training $STEPS steps on the synthetic config"
$RF generate --config configs/synthetic.yaml --output "$OUT/data" > "$OUT/generate.log" 2>&1
run_sampled train $RF train --config configs/synthetic.yaml --output "$OUT/run" data.root="$OUT/data" \
  train.max_steps=$STEPS train.max_time_s=0 train.log_every_steps=100 train.val_every_steps=0 \
  train.checkpoint_every_steps=500 train.epochs=100000

echo "== 2/3 evaluating one $FRAMES-frame sequence"
$RF generate --config configs/synthetic.yaml --output "$OUT/long" synthetic.num_train_sequences=1 \
  synthetic.num_val_sequences=1 synthetic.num_test_sequences=1 synthetic.frames_per_sequence=$FRAMES \
  > "$OUT/generate_long.log" 2>&1
run_sampled eval $RF eval --config configs/synthetic.yaml --checkpoint "$OUT/run/checkpoints/last.pt" \
  --output "$OUT/eval" data.root="$OUT/long" eval.max_pose_jump_m=100

echo "== 3/3 rayfusion infer over the same $FRAMES frames as a folder recording (a user's layout), pngs written"
# The folder layout over the generated test scene's own files: rgb/, gt/ and poses/ link to its colour, depth
# and pose folders, sparse/ to its depth too (the 300 points are drawn from it by data.eval_sparse), and K.txt
# is its depth intrinsics' 3x3.
SCENE=$(ls -d "$OUT"/long/scans/synth_test_* | head -1)
REC=$OUT/recording
mkdir -p "$REC"
ln -s "$(realpath "$SCENE/color")" "$REC/rgb"
ln -s "$(realpath "$SCENE/depth")" "$REC/gt"
ln -s "$(realpath "$SCENE/depth")" "$REC/sparse"
ln -s "$(realpath "$SCENE/pose")" "$REC/poses"
head -3 "$SCENE/intrinsic/intrinsic_depth.txt" | awk '{print $1, $2, $3}' > "$REC/K.txt"
run_sampled infer $RF infer --config configs/synthetic.yaml --checkpoint "$OUT/run/checkpoints/last.pt" \
  --output "$OUT/infer" data.name=folder data.root="$REC" data.eval_sparse.policy=random_points \
  data.eval_sparse.num_points=300 eval.max_pose_jump_m=100

/usr/bin/python3 scripts/soak_report.py "$OUT"

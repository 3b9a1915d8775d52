#!/usr/bin/env bash
# The API tests' fixture, made with the real binary: a 4-frame 48x32 synthetic recording in the folder
# layout, a checkpoint after one training step on it (the ungated fusion, so that the carried state changes
# the output from the second frame on), its TorchScript export at 48x32 and one for batches of 2 (which the
# API refuses).
#   tests/api/make_fixture.sh BUILD/rayfusion OUT_DIR
set -euo pipefail
bin=$1
out=$2
rm -rf "$out"
mkdir -p "$out"
"$bin" generate --output "$out/synthetic" synthetic.num_train_sequences=1 synthetic.num_val_sequences=0 \
  synthetic.num_test_sequences=0 synthetic.frames_per_sequence=4 synthetic.width=48 synthetic.height=32 \
  system.log_level=warn
"$bin" train --output "$out/run" data.root="$out/synthetic" data.train_split=scannetv2_train.txt \
  data.val_split=none.txt data.sparse.num_points=30 data.clip.length=2 train.batch_size=1 train.max_steps=1 \
  train.val_every_steps=0 model.spn.iterations=2 model.depth_max_m=8 model.fusion.gated=false \
  system.precision=fp32 system.log_level=warn > /dev/null
"${RAYFUSION_PYTHON:-/usr/bin/python3}" "$(dirname "$0")/make_folder_recording.py" "$out/synthetic/scans/synth_train_000" "$out/recording"
"$bin" export --checkpoint "$out/run/checkpoints/last.pt" --height 32 --width 48 --output "$out/export.pt" \
  system.log_level=warn > /dev/null
"$bin" export --checkpoint "$out/run/checkpoints/last.pt" --height 32 --width 48 --batch 2 \
  --output "$out/export_batch2.pt" system.log_level=warn > /dev/null
echo "fixture: $out"

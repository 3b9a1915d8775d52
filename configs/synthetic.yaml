# The built-in default data: procedural rooms rendered by `rayfusion generate` into data/synthetic in
# the ScanNet export layout (so the scannet reader loads it). Sized for CPU training on 2 cores.
_base_: scannet.yaml
data:
  root: data/synthetic
  train_split: scannetv2_train.txt
  val_split: scannetv2_val.txt
  test_split: scannetv2_test.txt
  sparse:
    policy: random_points
    num_points: 100       # about 0.8 % of a 96x128 frame, like 300 points of a 240x320 ScanNet frame (0.4 %)
  clip:
    # 4-frame clips train the fused state three frames deep, closer to the 40-frame videos it is evaluated
    # on (on 2-frame clips fusion lost to single-view in the 10-minute demo; docs/history/measured.md).
    length: 4
    stride: 2
  augment:
    crop_height: 0
    crop_width: 0
model:
  depth_max_m: 8.0
synthetic:
  num_train_sequences: 8
  num_val_sequences: 1
  num_test_sequences: 2
  frames_per_sequence: 40
  # Small frames so that a CPU demo trains enough steps in minutes (the model's cost grows with pixels).
  height: 96
  width: 128
train:
  epochs: 1000            # bounded by train.max_time_s in scripts/demo.sh
  batch_size: 1           # 1 clip x 4 frames: the frames per step of the former 2 clips x 2 frames
  lr_milestones: []
  log_every_steps: 10
  val_every_steps: 50
  val_max_frames: 20
  checkpoint_every_steps: 25
eval:
  units: m
  depth_max_m: 8.0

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
    num_points: 300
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
  height: 240
  width: 320
train:
  epochs: 1000
  batch_size: 2
  lr_milestones: []
eval:
  units: m
  depth_max_m: 8.0

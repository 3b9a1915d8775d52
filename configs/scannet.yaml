# ScanNetV2 (paper settings): d in [0.001, 10] m, 512x384 crops, 300 random GT samples per frame,
# milestones {10, 15, 20, 25}, 30 epochs; evaluated below 10 m in m and 1/m.
_base_: base.yaml
data:
  name: scannet
  root: data/scannet
  train_split: scannetv2_train.txt
  val_split: scannetv2_val.txt
  test_split: scannetv2_test.txt
  sparse:
    policy: random_points
    num_points: 300
  augment:
    crop_height: 384
    crop_width: 512
model:
  depth_min_m: 0.001
  depth_max_m: 10.0
train:
  epochs: 30
  lr_milestones: [10, 15, 20, 25]
eval:
  units: m
  depth_min_m: 0.0
  depth_max_m: 10.0

# VOID (paper settings): its own 1500-point sparse maps, d in [0.001, 6] m, 512x384 crops,
# milestones {30, 40, 50, 60, 70}, 80 epochs; evaluated in [0.2, 5.0] m, in mm and 1/km.
_base_: base.yaml
data:
  name: void
  root: data/void
  train_split: train
  val_split: test
  test_split: test
  void:
    density: 1500
  sparse:
    policy: dataset
  augment:
    crop_height: 384
    crop_width: 512
model:
  depth_min_m: 0.001
  depth_max_m: 6.0
train:
  epochs: 80
  lr_milestones: [30, 40, 50, 60, 70]
eval:
  units: mm
  depth_min_m: 0.2
  depth_max_m: 5.0

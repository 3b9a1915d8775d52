# KITTI depth completion (paper settings): its LiDAR maps, d in [0.1, 90] m, 1216x240 crops,
# milestones {30, 40, 50, 60, 70}, 100 epochs; evaluated on all GT > 0, in mm and 1/km.
_base_: base.yaml
data:
  name: kitti
  root: data/kitti
  train_split: train
  val_split: val
  test_split: val
  sparse:
    policy: dataset
  augment:
    crop_height: 240
    crop_width: 1216
  folder:
    # KITTI's own png convention, as infer writes below: a completed KITTI frame read back by the folder reader.
    sparse_scale: 256.0
    gt_scale: 256.0
infer:
  depth_png_scale: 256.0   # 90 m does not fit a uint16 png in mm
model:
  depth_min_m: 0.1
  depth_max_m: 90.0
train:
  epochs: 100
  lr_milestones: [30, 40, 50, 60, 70]
eval:
  units: mm
  depth_min_m: 0.0
  depth_max_m: 1000000.0
  distance_bands_m: [0, 20, 40, 80]   # the errors per distance band KITTI users compare
  # A car at 10 Hz moves 1-3 m between frames: the indoor 1 m jump limit would run every frame single-view.
  max_pose_jump_m: 5.0

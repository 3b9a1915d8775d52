# The real HoloLens 2 walk of ../shared/data (ScanNet export layout, one 200-frame recording, 540x360,
# dense time-of-flight depth as ground truth, 300 random GT samples per frame as the sparse input):
# train on frames 0-139, validate on 140-149, evaluate on the held-out frames 150-199 (about 4 m of walk
# the model never saw). Point data.root at your own ScanNet-layout export to use your data instead.
#   build/rayfusion train --config configs/hololens.yaml --output out/hololens/run train.max_time_s=600
#   build/rayfusion eval  --config configs/hololens.yaml --checkpoint out/hololens/run/best.pt --output out/hololens/eval
_base_: scannet.yaml
data:
  root: ../shared/data/scannet
  train_split: ""
  val_split: ""
  test_split: ""
  train_frames: [0, 140]
  val_frames: [140, 150]
  test_frames: [150, 200]
  clip:
    length: 2
    stride: 1
  augment:
    # Random 160x224 crops keep a CPU training step short; evaluation runs on whole 540x360 frames.
    crop_height: 160
    crop_width: 224
model:
  depth_max_m: 8.0        # the walk's depth stays below 8 m
train:
  epochs: 1000            # bounded by train.max_time_s
  batch_size: 2
  lr_milestones: []
  log_every_steps: 10
  val_every_steps: 50
  val_max_frames: 10
  checkpoint_every_steps: 25
eval:
  units: m
  depth_max_m: 8.0

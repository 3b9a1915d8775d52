# The real-KITTI recipe (docs/history/kitti.md): KITTI raw drive 2011_09_26_drive_0009_sync in the depth-completion
# layout (../shared/data/kitti_gt: both colour cameras, the frame's own LiDAR sweep as the sparse input, about
# 4 % of pixels; the benchmark-style accumulated ground truth, about 25 %), frames resized to 621x188 at load.
# Trains on stems 5-35 of both cameras (frame indices 0-30), validates and evaluates on stems 36-45 (indices
# 31-40: about 12 m of street the model never saw). Metrics in the benchmark's units (mm, 1/km), on every GT
# pixel, and per distance band (0-20, 20-40, 40-80 m). Point data.root at your own KITTI depth-completion
# folder (train/<drive>/proj_depth/... beside raw/<date>/...) and the frame ranges at your split.
#   build/rayfusion train --config configs/kitti_real.yaml --output out/kitti/run
#   build/rayfusion eval  --config configs/kitti_real.yaml --checkpoint out/kitti/run/checkpoints/last.pt --output out/kitti/eval \
#                         model.spn.reset_sparse=false
# Training keeps NLSPN's reset to the sparse input on (the default, what was measured); evaluating without it
# scores better on KITTI (docs/history/kitti.md: a single raw sweep holds see-through and noisy returns that the
# benchmark's ground truth filters, and re-imposing them spreads them): 484.8 against 504.0 mm MAE.
_base_: kitti.yaml
data:
  root: ../shared/data/kitti_gt
  train_split: train      # the sample has one folder; the frame ranges below split it in time
  val_split: train
  test_split: train
  train_frames: [0, 31]
  val_frames: [31, 41]
  test_frames: [31, 41]
  resize:
    factor: 0.5           # 621x188: a CPU step at a quarter of the pixels; K is scaled with the frames
  clip:
    length: 2             # 2-frame clips with the state detached, as the walk's recipe
    stride: 1
  augment:
    # The LiDAR and the ground truth cover only the lower two thirds of a KITTI image (the paper's 1216x240
    # crops are its bottom rows): 128-row crops of the bottom keep every GT row of a 188-row frame and skip
    # the sky, at two thirds of a 176-row crop's cost.
    crop_height: 128
    crop_width: 512
    crop_rows: bottom
    hflip: true
    color_jitter: 0.0
model:
  depth_min_m: 0.1        # the paper's KITTI range
  depth_max_m: 90.0
system:
  precision: auto
train:
  epochs: 100000          # bounded by train.max_time_s
  max_time_s: 3600        # the issue's budget: 60 minutes on 2 cores
  detach_state: true
  batch_size: 1
  lr_schedule: cosine     # over the run's budget (max_time_s here)
  lr_decay_start: 0.3
  lr_min_factor: 0.05
  log_every_steps: 20
  val_every_steps: 400
  val_max_frames: 20      # both cameras' 10 held-out frames
  checkpoint_every_steps: 100
eval:
  # mm and 1/km on every GT pixel, per distance band, fusing across KITTI's 1-3 m frame steps: from kitti.yaml
  units: mm

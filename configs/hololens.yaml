# The real-data recipe (docs/history/real-data-ablations.md), on the HoloLens 2 walk of ../shared/data (ScanNet export layout,
# one 200-frame recording, 540x360, dense time-of-flight depth as ground truth, 300 random GT samples per
# frame as the sparse input): frames resized to 270x180 at load, train on frames 0-139, validate on 140-149,
# evaluate on the held-out frames 150-199 (about 4 m of walk the model never saw). What it sets and why is
# the outcome of the ablations in docs/history/real-data-ablations.md. Point data.root at your own ScanNet-layout export
# (and data.train_frames / val_frames / test_frames at its frames) to train on your data.
#   build/rayfusion train --config configs/hololens.yaml --output out/hololens/run train.max_time_s=1800
#   build/rayfusion eval  --config configs/hololens.yaml --checkpoint out/hololens/run/checkpoints/last.pt --output out/hololens/eval
_base_: scannet.yaml
data:
  root: ../shared/data/scannet
  train_split: ""
  val_split: ""
  test_split: ""
  train_frames: [0, 140]
  val_frames: [140, 150]
  test_frames: [150, 200]
  resize:
    factor: 0.5           # 270x180: a CPU step at a quarter of the pixels; K is scaled with the frames
  clip:
    # 2-frame clips with the state detached (train.detach_state): 1451 steps in 30 minutes here beat the
    # 3-frame clips' fewer steps (docs/history/real-data-ablations.md: 28.4 / 29.0 mm then; with the gated fusion, now the default, 26.1 mm fused / 28.9 single-view on frames 150-199).
    length: 2
    stride: 1
  augment:
    # 176x256 random crops of the 270x180 frames; no flip or colour jitter (what the ablations ran).
    crop_height: 176
    crop_width: 256
    hflip: false
    color_jitter: 0.0
    # Density augmentation (docs/history/sparsity.md): half of the clips keep a share of their 300 points drawn
    # log-uniformly in [0.05, 1] (15-300 points), so that one checkpoint serves sparser and varying inputs, and
    # the fall-back gate below sees pixels far from every sample.
    sparse_density_min: 0.05
    sparse_density_prob: 0.5
model:
  depth_max_m: 10.0
  # A learnt per-pixel fall-back of D_t, before NLSPN, to the inverse-distance blend of the samples around
  # each pixel (src/models/nearest_fill_gate.h; docs/history/sparsity.md, fifth sitting): far from every
  # sample the regression alone is worse than nearest fill (157 against 112 mm single-view at 30 points;
  # with the gate 97.7, fused 53.7, and at 300 points 26.0 / 18.4 mm).
  nearest_fill_gate: true
  nearest_fill_gate_fill: neighbours
  # The fused path's sparse input keeps each frame's samples for 10 frames, reprojected with the poses
  # (src/models/sample_accumulation.h; docs/history/sparsity.md, fourth sitting: at 30 points a frame fused
  # 104.2 -> 58.8 mm, at 300 points 25.1 -> 20.6). Training frames see their own samples only
  # (train.accumulate_samples: false), so the checkpoint is the one the recipe trained before.
  sample_accumulation:
    max_age_frames: 10
system:
  # Convolutions in bf16 where the CPU has native bf16 (src/models/compute_precision.h; `rayfusion info`
  # says bf16: native), fp32 elsewhere: 1.4x the steps of fp32 in the same 30 minutes here. A checkpoint
  # trained in bf16 infers in fp32 with the same MAE.
  precision: auto
train:
  epochs: 1000            # bounded by train.max_time_s
  detach_state: true
  batch_size: 1
  lr_milestones: [3]       # lr halved after 3 epochs (417 steps: the first 9 of the 30 minutes on 2 cores)
  log_every_steps: 20
  val_every_steps: 100
  val_max_frames: 10
  checkpoint_every_steps: 50
eval:
  units: m
  depth_max_m: 10.0
  distance_bands_m: [0, 1.5, 2.5, 10]   # near (30 % of the held-out pixels), mid, far: near depth matters most to robots and AR

# Issue 12's controlled real-data protocol (the README's ablation table): the HoloLens 2 walk of ../shared/data
# resized to 270x180 at load (K scaled), 176x256 random crops, 300 GT samples per frame as the sparse input,
# batch 1, 2-frame clips with the state detached between frames, no flip, no colour jitter, planes over
# [0.001, 10] m, AdamW 1e-3; train on frames 0-139, evaluate on the held-out frames 150-199.
#   scripts/ablate.sh --config configs/hololens_half.yaml --steps 600 --jobs 2 baseline= ...
_base_: hololens.yaml
data:
  resize:
    factor: 0.5
  clip:
    length: 2
    stride: 1
  augment:
    crop_height: 176
    crop_width: 256
    hflip: false
    color_jitter: 0.0
model:
  depth_max_m: 10.0
train:
  batch_size: 1
  detach_state: true
  log_every_steps: 20
eval:
  depth_max_m: 10.0

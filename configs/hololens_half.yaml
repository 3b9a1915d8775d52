# Issue 12's controlled real-data protocol (the README's ablation table): the HoloLens 2 walk of ../shared/data
# resized to 270x180 at load (K scaled), 176x256 random crops, 300 GT samples per frame as the sparse input,
# batch 1, 2-frame clips with the state detached between frames, no flip, no colour jitter, planes over
# [0.001, 10] m, AdamW 1e-3; train on frames 0-139, evaluate on the held-out frames 150-199.
#   scripts/ablate.sh --config configs/hololens_half.yaml --steps 600 --jobs 2 baseline= ...
# It differs from the recipe (hololens.yaml) only in its 2-frame clips with the state detached.
_base_: hololens.yaml
data:
  clip:
    length: 2
    stride: 1
train:
  detach_state: true

# The controlled real-data protocol of the walk's ablations (docs/history/real-data-ablations.md): the HoloLens 2 walk of ../shared/data
# resized to 270x180 at load (K scaled), 176x256 random crops, 300 GT samples per frame as the sparse input,
# batch 1, 2-frame clips with the state detached between frames, no flip, no colour jitter, planes over
# [0.001, 10] m, AdamW 1e-3; train on frames 0-139, evaluate on the held-out frames 150-199.
#   scripts/ablate.sh --config configs/hololens_half.yaml --steps 600 --jobs 2 baseline= ...
# The recipe (hololens.yaml) now trains exactly so (2-frame clips, state detached), in bf16; this file keeps
# the protocol's name and its fp32 arithmetic, which the ablation table was measured with.
_base_: hololens.yaml
data:
  clip:
    length: 2
    stride: 1
system:
  precision: fp32
train:
  detach_state: true

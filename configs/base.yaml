# Settings shared by every dataset config. Defaults for all keys live in the options structs' bindings
# (src/core/option_binder.h; `rayfusion info --all-keys` lists them with units); only what differs from them
# belongs here.
model:
  name: rayfusion
  num_planes: 16          # paper: D = 16
train:
  batch_size: 4           # paper
  lr: 0.001               # paper: AdamW 1e-3
  weight_decay: 0.0001    # paper
  lr_gamma: 0.5           # paper: lr halved at each milestone

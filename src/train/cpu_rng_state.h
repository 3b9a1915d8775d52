// The state of LibTorch's default CPU generator (what torch::rand, dropout and weight initialisation draw
// from), read and written under its lock: checkpoints save and restore it, the trainer puts it back after
// building the weight average's model, and recomputed frames replay their draws.
#pragma once

#include <torch/torch.h>

namespace rayfusion {

torch::Tensor CpuRngState();
void SetCpuRngState(const torch::Tensor& state);

}  // namespace rayfusion

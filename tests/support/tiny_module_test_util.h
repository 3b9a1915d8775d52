// A module small enough for checkpoint and weight-average tests: a Linear (parameters) and a BatchNorm1d
// (floating-point and integer buffers), with the names a PyTorch user would give them.
#pragma once

#include <torch/torch.h>

namespace rayfusion::testing {

struct TinyImpl : torch::nn::Module {
  explicit TinyImpl(int64_t hidden = 4) {
    fc = register_module("fc", torch::nn::Linear(3, hidden));
    bn = register_module("bn", torch::nn::BatchNorm1d(hidden));
  }
  torch::Tensor forward(const torch::Tensor& x) { return bn->forward(fc->forward(x)); }
  torch::nn::Linear fc{nullptr};
  torch::nn::BatchNorm1d bn{nullptr};
};
TORCH_MODULE(Tiny);

}  // namespace rayfusion::testing

// The pseudo-3D convolution of CostDCNet's dense 3D U-Net: a spatial Conv3d(1,3,3)+BN+ELU followed by a
// depth Conv3d(3,1,1)+BN+ELU. It sees a 3x3x3 neighbourhood at about a third of a full 3x3x3 conv's
// parameters and multiply-adds, which is what keeps the 1/4-resolution volumes affordable on a CPU.
#pragma once

#include <torch/torch.h>

#include "models/batch_norm.h"

namespace rayfusion {

class Pseudo3dConvImpl : public torch::nn::Module {
 public:
  Pseudo3dConvImpl(int64_t in_channels, int64_t out_channels);
  // x: B x in_channels x D x h x w -> B x out_channels x D x h x w.
  torch::Tensor forward(const torch::Tensor& x);

 private:
  torch::nn::Conv3d conv1{nullptr};  // (1, 3, 3): spatial
  SyncBatchNorm3d bn1{nullptr};  // synchronous under data-parallel training
  torch::nn::Conv3d conv2{nullptr};  // (3, 1, 1): along the rays (depth planes)
  SyncBatchNorm3d bn2{nullptr};  // synchronous under data-parallel training
};
TORCH_MODULE(Pseudo3dConv);

}  // namespace rayfusion

// The pseudo-3D convolution of CostDCNet's dense 3D U-Net: a spatial Conv3d(1,3,3)+BN+ELU followed by a
// depth Conv3d(3,1,1)+BN+ELU. It sees a 3x3x3 neighbourhood at about a third of a full 3x3x3 conv's
// parameters and multiply-adds, which is what keeps the 1/4-resolution volumes affordable on a CPU.
// Both run as 2D convs on channels-last views of the volume (volume_layout.h); a BatchNorm2d over the
// (B D) x C x h x w or B x C x D x (h w) view has exactly the statistics of a BatchNorm3d over the volume.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "models/batch_norm.h"

namespace rayfusion {

class Pseudo3dConvImpl : public torch::nn::Module {
 public:
  Pseudo3dConvImpl(int64_t in_channels, int64_t out_channels);
  // x: B x in_channels x D x h x w -> B x out_channels x D x h x w, ChannelsLast3d.
  torch::Tensor forward(const torch::Tensor& x);
  // The same for an input given as channel blocks, in the order of the input channels: a 5-D block
  // (B x c x D x h x w) varies along the planes, a 4-D one (B x c x h x w) is the same on every plane
  // (the cost volume's image features). The spatial conv of such a block is the same on every plane too,
  // so it runs once on the map and is added to each plane's: for the U-Net's first conv, 48 of its 80
  // input channels at 1/16 of the work, no broadcast volume to build, and in training no input gradient
  // for the sparse channels (they have none) nor the D-fold sum of the image channels' (ExpandBackward).
  torch::Tensor ForwardBlocks(const std::vector<torch::Tensor>& parts);  // not an overload: Sequential needs one forward

 private:
  // conv2 + bn2 + ELU of conv1's activated output y ((B D) x Co x h x w, the plane view).
  torch::Tensor AlongRays(const torch::Tensor& y, int64_t B, int64_t h, int64_t w);

  // Conv3d modules hold the weights (names and shapes as CostDCNet's, so checkpoints read either way);
  // forward runs them as conv2d on views.
  torch::nn::Conv3d conv1{nullptr};  // (1, 3, 3): spatial
  SyncBatchNorm2d bn1{nullptr};  // synchronous under data-parallel training
  torch::nn::Conv3d conv2{nullptr};  // (3, 1, 1): along the rays (depth planes)
  SyncBatchNorm2d bn2{nullptr};
};
TORCH_MODULE(Pseudo3dConv);

}  // namespace rayfusion

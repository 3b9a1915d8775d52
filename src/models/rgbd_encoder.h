// The 2D residual RGB-D encoder of the cost volume (CostDCNet style): conv3x3 + three residual stages at
// 1/1, 1/2 and 1/4 of the input resolution, each stage's features reduced to a few channels by a 1x1
// head and brought to 1/4 resolution (average pooling), giving the multi-scale image features that are
// broadcast along the depth planes.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "models/batch_norm.h"

namespace rayfusion {

// A ResNet basic block: two 3x3 convs with BN and ReLU, a 1x1 projection shortcut when the shape changes.
class BasicBlock2dImpl : public torch::nn::Module {
 public:
  BasicBlock2dImpl(int64_t in_channels, int64_t out_channels, int64_t stride);
  torch::Tensor forward(const torch::Tensor& x);

 private:
  torch::nn::Conv2d conv1{nullptr};
  SyncBatchNorm2d bn1{nullptr};
  torch::nn::Conv2d conv2{nullptr};
  SyncBatchNorm2d bn2{nullptr};
  torch::nn::Sequential downsample{nullptr};  // empty when the identity shortcut fits
};
TORCH_MODULE(BasicBlock2d);

class RgbdEncoderImpl : public torch::nn::Module {
 public:
  // `channels`: the three stage widths (1/1, 1/2, 1/4); `feature_channels`: what each head outputs;
  // `blocks_per_stage`: residual blocks per stage (the first of a stage changes width / stride).
  RgbdEncoderImpl(int64_t in_channels, const std::vector<int64_t>& channels, int64_t feature_channels,
                  int64_t blocks_per_stage = 1);
  // x: B x in_channels x H x W (H, W multiples of 4) -> B x 3*feature_channels x H/4 x W/4.
  torch::Tensor forward(const torch::Tensor& x);
  int64_t out_channels() const { return 3 * feature_channels_; }

 private:
  int64_t feature_channels_;
  torch::nn::Conv2d conv1{nullptr};
  SyncBatchNorm2d bn1{nullptr};
  torch::nn::Sequential layer1{nullptr};  // 1/1
  torch::nn::Sequential layer2{nullptr};  // 1/2
  torch::nn::Sequential layer3{nullptr};  // 1/4
  torch::nn::Conv2d head1{nullptr};
  torch::nn::Conv2d head2{nullptr};
  torch::nn::Conv2d head3{nullptr};
};
TORCH_MODULE(RgbdEncoder);

}  // namespace rayfusion

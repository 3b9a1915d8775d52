// The dense 3D U-Net of the cost volume (CostDCNet's f_maps): per level two pseudo-3D convs, max-pool 2
// between levels (the D planes halve too: 16 -> 8 -> 4 -> 2), nearest upsampling to the skip's size,
// skip concatenation and two pseudo-3D convs per decoder level, then a 1x1x1 conv to the output channels.
// Sizes that do not halve evenly are handled by ceil-mode pooling and upsampling to the skip's size.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "models/pseudo3d_conv.h"

namespace rayfusion {

class UNet3dImpl : public torch::nn::Module {
 public:
  UNet3dImpl(int64_t in_channels, const std::vector<int64_t>& feature_maps, int64_t out_channels);
  // x: B x in_channels x D x h x w -> B x out_channels x D x h x w. Taken by value: a caller that moves
  // its input in lets it be freed after the first conv (at inference the input and the decoders'
  // concatenations are the largest tensors of the step).
  torch::Tensor forward(torch::Tensor x);
  // The same for an input given as channel blocks in channel order, volumes and plane-invariant maps
  // (Pseudo3dConvImpl::ForwardBlocks): the cost volume's image features enter without being broadcast.
  torch::Tensor ForwardBlocks(std::vector<torch::Tensor> parts);

 private:
  torch::nn::ModuleList encoders{nullptr};  // encoders.l: Sequential(Pseudo3dConv, Pseudo3dConv)
  torch::nn::ModuleList decoders{nullptr};  // decoders.j refines level L-2-j
  torch::nn::Conv3d final_conv{nullptr};
};
TORCH_MODULE(UNet3d);

}  // namespace rayfusion

#include "models/pseudo3d_conv.h"

#include "models/conv_batch_norm.h"
#include "models/volume_layout.h"

namespace rayfusion {

namespace F = torch::nn::functional;

Pseudo3dConvImpl::Pseudo3dConvImpl(int64_t in_channels, int64_t out_channels) {
  // No conv bias: the BatchNorm right after it has its own shift.
  conv1 = register_module("conv1", torch::nn::Conv3d(torch::nn::Conv3dOptions(in_channels, out_channels, {1, 3, 3})
                                                         .padding({0, 1, 1})
                                                         .bias(false)));
  bn1 = register_module("bn1", SyncBatchNorm2d(out_channels));
  conv2 = register_module("conv2", torch::nn::Conv3d(torch::nn::Conv3dOptions(out_channels, out_channels, {3, 1, 1})
                                                         .padding({1, 0, 0})
                                                         .bias(false)));
  bn2 = register_module("bn2", SyncBatchNorm2d(out_channels));
}

torch::Tensor Pseudo3dConvImpl::forward(const torch::Tensor& x) {
  const int64_t B = x.size(0), h = x.size(3), w = x.size(4);
  // Channels-last weights: LibTorch's channels-last conv2d is fastest with both operands in that layout.
  const torch::Tensor w1 = conv1->weight.squeeze(2).contiguous(at::MemoryFormat::ChannelsLast);  // Co x Ci x 3 x 3
  const torch::Tensor w2 = conv2->weight.squeeze(4).contiguous(at::MemoryFormat::ChannelsLast);  // Co x Co x 3 x 1
  const torch::Tensor y =
      ConvBatchNormActivation(PlaneView(x), w1, F::Conv2dFuncOptions().padding({1, 1}), *bn1, NormActivation::kElu);
  const torch::Tensor z = ConvBatchNormActivation(RayView(FromPlaneView(y, B)), w2, F::Conv2dFuncOptions().padding({1, 0}),
                                                  *bn2, NormActivation::kElu);
  return FromRayView(z, h, w);
}

}  // namespace rayfusion

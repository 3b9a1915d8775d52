#include "models/pseudo3d_conv.h"

namespace rayfusion {

namespace F = torch::nn::functional;

Pseudo3dConvImpl::Pseudo3dConvImpl(int64_t in_channels, int64_t out_channels) {
  // No conv bias: the BatchNorm right after it has its own shift.
  conv1 = register_module("conv1", torch::nn::Conv3d(torch::nn::Conv3dOptions(in_channels, out_channels, {1, 3, 3})
                                                         .padding({0, 1, 1})
                                                         .bias(false)));
  bn1 = register_module("bn1", SyncBatchNorm3d(out_channels));
  conv2 = register_module("conv2", torch::nn::Conv3d(torch::nn::Conv3dOptions(out_channels, out_channels, {3, 1, 1})
                                                         .padding({1, 0, 0})
                                                         .bias(false)));
  bn2 = register_module("bn2", SyncBatchNorm3d(out_channels));
}

torch::Tensor Pseudo3dConvImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = F::elu(bn1->forward(conv1->forward(x)), F::ELUFuncOptions().inplace(true));
  return F::elu(bn2->forward(conv2->forward(y)), F::ELUFuncOptions().inplace(true));
}

}  // namespace rayfusion

#include "models/conv_batch_norm.h"

#include "core/error.h"
#include "models/compute_precision.h"
#include "models/cpu_kernels.h"

namespace rayfusion {

namespace F = torch::nn::functional;

torch::Tensor ConvBatchNorm(const torch::Tensor& x, const torch::Tensor& weight, F::Conv2dFuncOptions options,
                            SyncBatchNorm2dImpl& bn) {
  RAYFUSION_CHECK(weight.dim() == 4 && weight.size(0) == bn.num_features, "conv + batch norm: weight ", weight.sizes(),
                  " does not give the ", bn.num_features, " channels of the batch norm");
  if (bn.is_training() || !UseCpuInferenceKernel(x)) return bn.forward(PrecisionConv2d(x, weight, options));
  const torch::Tensor scale = bn.weight * torch::rsqrt(bn.running_var + bn.eps);
  torch::Tensor folded = weight * scale.view({-1, 1, 1, 1});
  // Both operands channels-last when the input is: LibTorch's fastest conv2d on this kind of machine.
  if (x.is_contiguous(at::MemoryFormat::ChannelsLast)) folded = folded.contiguous(at::MemoryFormat::ChannelsLast);
  return PrecisionConv2d(x, folded, options.bias(bn.bias - bn.running_mean * scale));
}

torch::Tensor ConvBatchNorm(const torch::Tensor& x, const torch::nn::Conv2dImpl& conv, SyncBatchNorm2dImpl& bn) {
  RAYFUSION_CHECK(!conv.bias.defined(), "conv + batch norm: the conv has a bias (the batch norm's shift replaces it)");
  const auto& o = conv.options;
  RAYFUSION_CHECK(c10::get_if<torch::enumtype::kZeros>(&o.padding_mode()) != nullptr,
                  "conv + batch norm: only zero padding is supported");
  return ConvBatchNorm(
      x, conv.weight,
      F::Conv2dFuncOptions().stride(o.stride()).padding(o.padding()).dilation(o.dilation()).groups(o.groups()), bn);
}

}  // namespace rayfusion

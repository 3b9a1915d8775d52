#include "models/conv_batch_norm.h"

#include "core/error.h"
#include "models/compute_precision.h"
#include "models/kernels/batch_norm_activation.h"
#include "models/kernels/kernel_path.h"

namespace rayfusion {

namespace F = torch::nn::functional;

bool FoldsBatchNorm(const torch::Tensor& x, const SyncBatchNorm2dImpl& bn) {
  return !bn.is_training() && kernels::InferenceOnlyForm(x);
}

std::pair<torch::Tensor, torch::Tensor> InferenceScaleShift(const SyncBatchNorm2dImpl& bn) {
  const torch::Tensor scale = bn.weight * torch::rsqrt(bn.running_var + bn.eps);
  return {scale, bn.bias - bn.running_mean * scale};
}

namespace {

void CheckConvBatchNorm(const torch::Tensor& weight, const SyncBatchNorm2dImpl& bn) {
  RAYFUSION_CHECK(weight.dim() == 4 && weight.size(0) == bn.num_features, "conv + batch norm: weight ", weight.sizes(),
                  " does not give the ", bn.num_features, " channels of the batch norm");
}

// The eval-mode batch norm folded into the conv: its weight and the options with the bias.
std::pair<torch::Tensor, F::Conv2dFuncOptions> Folded(const torch::Tensor& x, const torch::Tensor& weight,
                                                      F::Conv2dFuncOptions options, const SyncBatchNorm2dImpl& bn) {
  const auto [scale, shift] = InferenceScaleShift(bn);
  torch::Tensor folded = weight * scale.view({-1, 1, 1, 1});
  // Both operands channels-last when the input is: LibTorch's fastest conv2d on this kind of machine.
  if (x.is_contiguous(at::MemoryFormat::ChannelsLast)) folded = folded.contiguous(at::MemoryFormat::ChannelsLast);
  return {folded, options.bias(shift)};
}

}  // namespace

torch::Tensor ConvBatchNorm(const torch::Tensor& x, const torch::Tensor& weight, F::Conv2dFuncOptions options,
                            SyncBatchNorm2dImpl& bn) {
  CheckConvBatchNorm(weight, bn);
  if (!FoldsBatchNorm(x, bn)) return bn.forward(PrecisionConv2d(x, weight, options));
  const auto [folded, folded_options] = Folded(x, weight, std::move(options), bn);
  return PrecisionConv2d(x, folded, folded_options);
}

namespace {

F::Conv2dFuncOptions BiasFreeConvOptions(const torch::nn::Conv2dImpl& conv) {
  RAYFUSION_CHECK(!conv.bias.defined(), "conv + batch norm: the conv has a bias (the batch norm's shift replaces it)");
  const auto& o = conv.options;
  RAYFUSION_CHECK(c10::get_if<torch::enumtype::kZeros>(&o.padding_mode()) != nullptr,
                  "conv + batch norm: only zero padding is supported");
  return F::Conv2dFuncOptions().stride(o.stride()).padding(o.padding()).dilation(o.dilation()).groups(o.groups());
}

}  // namespace

torch::Tensor ConvBatchNorm(const torch::Tensor& x, const torch::nn::Conv2dImpl& conv, SyncBatchNorm2dImpl& bn) {
  return ConvBatchNorm(x, conv.weight, BiasFreeConvOptions(conv), bn);
}

torch::Tensor ConvBatchNormActivation(const torch::Tensor& x, const torch::Tensor& weight, F::Conv2dFuncOptions options,
                                      SyncBatchNorm2dImpl& bn, NormActivation activation) {
  if (bn.is_training()) return kernels::BatchNormActivation(PrecisionConv2d(x, weight, options), bn, activation);
  CheckConvBatchNorm(weight, bn);
  if (!FoldsBatchNorm(x, bn)) {
    torch::Tensor y = bn.forward(PrecisionConv2d(x, weight, options));
    return ActivateInPlace(y, ConvActivationOf(activation));
  }
  // Folded, and the activation inside the conv where oneDNN can (fused_conv.h).
  const auto [folded, folded_options] = Folded(x, weight, std::move(options), bn);
  return PrecisionConv2dActivation(x, folded, folded_options, ConvActivationOf(activation));
}

torch::Tensor ConvBatchNormActivation(const torch::Tensor& x, const torch::nn::Conv2dImpl& conv,
                                      SyncBatchNorm2dImpl& bn, NormActivation activation) {
  return ConvBatchNormActivation(x, conv.weight, BiasFreeConvOptions(conv), bn, activation);
}

torch::Tensor ConvBatchNormAddActivation(const torch::Tensor& x, const torch::nn::Conv2dImpl& conv,
                                         SyncBatchNorm2dImpl& bn, const torch::Tensor& residual, bool may_overwrite,
                                         NormActivation activation) {
  CheckConvBatchNorm(conv.weight, bn);
  if (!FoldsBatchNorm(x, bn)) {
    torch::Tensor y = ConvBatchNorm(x, conv, bn);
    y += residual;
    return ActivateInPlace(y, ConvActivationOf(activation));
  }
  const auto [folded, folded_options] = Folded(x, conv.weight, BiasFreeConvOptions(conv), bn);
  const torch::ScalarType type = ConvComputeType(x, folded);
  torch::Tensor sum = residual;
  if (sum.scalar_type() != type || !sum.is_contiguous(at::MemoryFormat::ChannelsLast)) {
    sum = residual.to(residual.options().dtype(type).memory_format(at::MemoryFormat::ChannelsLast));
  } else if (!may_overwrite) {
    sum = residual.clone(at::MemoryFormat::ChannelsLast);
  }
  return PrecisionConv2dActivation(x, folded, folded_options, ConvActivationOf(activation), sum);
}

}  // namespace rayfusion

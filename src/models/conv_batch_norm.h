// A bias-free 2D convolution followed by BatchNorm, with the BatchNorm folded into the convolution at
// inference: in eval mode bn(conv(x, w)) = conv(x, w * s) + (beta - mean * s), s = gamma / sqrt(var + eps)
// per output channel, one conv instead of a conv and a pass over its (often full-resolution) output.
// Folded only when the module is in eval mode and an inference-only form may run (kernels/kernel_path.h
// InferenceOnlyForm: a CPU float32 or bf16 input, no gradients, not tracing), so training, gradients and
// TorchScript export see the ordinary two ops.
#pragma once

#include <torch/torch.h>

#include <utility>

#include "models/batch_norm.h"

namespace rayfusion {

// Whether bn folds into the conv that reads x: bn in eval mode and InferenceOnlyForm(x).
bool FoldsBatchNorm(const torch::Tensor& x, const SyncBatchNorm2dImpl& bn);

// The eval-mode batch norm as a per-channel affine map {s, beta - mean * s}, s = gamma / sqrt(var + eps):
// what the folding above multiplies into the weight and adds as the bias.
std::pair<torch::Tensor, torch::Tensor> InferenceScaleShift(const SyncBatchNorm2dImpl& bn);

// bn(conv2d(x, weight, options)); weight Co x Ci x kh x kw, options without a bias.
torch::Tensor ConvBatchNorm(const torch::Tensor& x, const torch::Tensor& weight,
                            torch::nn::functional::Conv2dFuncOptions options, SyncBatchNorm2dImpl& bn);
// bn(conv(x)) for a bias-free Conv2d module (its weight, stride, padding, dilation and groups).
torch::Tensor ConvBatchNorm(const torch::Tensor& x, const torch::nn::Conv2dImpl& conv, SyncBatchNorm2dImpl& bn);

// act(bn(conv(x))) (NormActivation: ELU alpha 1 or ReLU): folded as above at inference, and while training
// the batch norm and activation as one kernel with its gradient where it applies (kernels/batch_norm_activation.h).
torch::Tensor ConvBatchNormActivation(const torch::Tensor& x, const torch::Tensor& weight,
                                      torch::nn::functional::Conv2dFuncOptions options, SyncBatchNorm2dImpl& bn,
                                      NormActivation activation);
torch::Tensor ConvBatchNormActivation(const torch::Tensor& x, const torch::nn::Conv2dImpl& conv,
                                      SyncBatchNorm2dImpl& bn, NormActivation activation);

// act(bn(conv(x)) + residual), a residual block's end. At inference the batch norm is folded and the
// residual is the fused conv's accumulated output (fused_conv.h): one pass instead of the conv's, the add's
// and the activation's. A residual that `may_overwrite` is then overwritten (e.g. a downsample branch's
// fresh output); else it is copied first (the block's own input).
torch::Tensor ConvBatchNormAddActivation(const torch::Tensor& x, const torch::nn::Conv2dImpl& conv,
                                         SyncBatchNorm2dImpl& bn, const torch::Tensor& residual, bool may_overwrite,
                                         NormActivation activation);

}  // namespace rayfusion

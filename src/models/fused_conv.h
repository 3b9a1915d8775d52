// A 2D convolution with its bias, an optional accumulation into an existing output and an optional ELU or
// ReLU, as one oneDNN primitive (post-ops): the activation is applied while the conv's output tile is still
// in registers, instead of a separate pass that reads and writes the whole output again. At 384 x 512 those
// passes took ~30 ms of a ~355 ms bf16 frame, being memory-bound (docs/history/speed-log.md). LibTorch 1.13 runs its
// convolutions on the same oneDNN (Debian's libdnnl 2.6, which it links) but does not expose post-ops, so
// this calls oneDNN directly. Inference only: no autograd record, no tracer support; the model uses it
// where an inference-only form may run (kernels/kernel_path.h InferenceOnlyForm) and keeps F::conv2d + the
// activation for training and export.
#pragma once

#include <torch/torch.h>

#include <string>

#include "models/kernels/batch_norm_activation.h"  // NormActivation

namespace rayfusion {

enum class ConvActivation { kNone, kElu, kRelu };
ConvActivation ConvActivationOf(NormActivation activation);

// The activation applied to y in place, as the separate pass the fused conv saves: the ELU op
// (kernels/volume_ops.h: its kernel at inference, else the torch op, which autograd records) or ReLU.
torch::Tensor& ActivateInPlace(torch::Tensor& y, ConvActivation activation);

// Whether this build calls oneDNN directly (libdnnl-dev found when it was configured).
bool FusedConvAvailable();
// "oneDNN 2.6.3" (the library's own version, at run time) or "" without it: `rayfusion info`.
std::string FusedConvLibrary();

// Whether FusedConv2dCpu runs this conv: built with oneDNN, CPU, x 4-D float32 or bf16 and the weight of
// the same type, one group, explicit padding, and no gradients or tracing (kernels::InferenceOnlyForm).
bool FusedConv2dApplies(const torch::Tensor& x, const torch::Tensor& weight,
                        const torch::nn::functional::Conv2dFuncOptions& options);

// act(conv2d(x, weight, options) [+ accumulate]); weight Co x Ci x kh x kw, the bias (options.bias(), float32
// or x's type) added before the activation. `accumulate`, when defined, must have the output's shape and
// x's type and is overwritten with the result (oneDNN's sum post-op), else a new channels-last tensor is
// returned. Precondition: FusedConv2dApplies. The same sums as F::conv2d (the same library's kernels).
torch::Tensor FusedConv2dCpu(const torch::Tensor& x, const torch::Tensor& weight,
                             const torch::nn::functional::Conv2dFuncOptions& options, ConvActivation activation,
                             torch::Tensor accumulate = {});

// The oneDNN implementation FusedConv2dCpu runs for this problem (e.g. "brgconv:avx512_core_bf16"; a
// "ref:" one is oneDNN's slow reference code), "" without oneDNN: for tests and diagnostics.
std::string FusedConv2dImplementation(const torch::Tensor& x, const torch::Tensor& weight,
                                      const torch::nn::functional::Conv2dFuncOptions& options,
                                      ConvActivation activation, bool accumulate = false);

// The reference the fused conv replaces: F::conv2d, the accumulation, then the activation (torch ops).
torch::Tensor UnfusedConv2d(const torch::Tensor& x, const torch::Tensor& weight,
                            const torch::nn::functional::Conv2dFuncOptions& options, ConvActivation activation,
                            const torch::Tensor& accumulate = {});

}  // namespace rayfusion

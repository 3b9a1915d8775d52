// Training-mode BatchNorm (batch statistics, biased variance) of N x C x H x W followed by an activation,
// as one op: the pseudo-3D convolutions' BN + ELU and the encoder's BN + ReLU while training. The kernels
// take one pass for the statistics and one for the output, channels-last, and the same two for the
// backward (the activation's derivative read off its output).
#pragma once

#include <torch/torch.h>

namespace rayfusion {

template <int SpatialDims>
class SyncBatchNormNdImpl;
using SyncBatchNorm2dImpl = SyncBatchNormNdImpl<2>;  // models/batch_norm.h

// The activation after a batch norm (ELU alpha 1, ReLU).
enum class NormActivation { kElu, kRelu };

namespace kernels {

// act(bn(x)) with bn's training or eval behaviour, its running statistics updated as torch's (momentum,
// unbiased running variance, num_batches_tracked). Dispatch: the kernels (autograd function with the
// gradients of x, weight and bias) for a training bn with gradients on, no synchronous reducer
// (batch_norm.h), momentum >= 0, a channels-last CPU float32 4-D x of more than one value per channel,
// outside the tracer, system.cpu_training_kernels on; otherwise the torch ops (bn's forward, then the
// activation in place).
torch::Tensor BatchNormActivation(const torch::Tensor& x, SyncBatchNorm2dImpl& bn, NormActivation activation);

}  // namespace kernels
}  // namespace rayfusion

// The fusion's "norm(x + sublayer(x))" (ray_fusion_stage.h) as one op: LayerNorm over the last dim of
// x + residual. LibTorch's LayerNorm ran 32-channel rows at ~6 GB/s (7.8 ms per 384 x 512 volume of tokens)
// plus the add's own pass; the kernel does both in one pass, each token's channels in registers.
#pragma once

#include <torch/torch.h>

#include <vector>

namespace rayfusion {
namespace kernels {

// torch::layer_norm(x + residual, normalized_shape, weight, bias, eps) (residual undefined = x alone).
// Dispatch: the kernel (no autograd record) for CPU float32 or bf16 x (bf16 in and out, the statistics in
// float, the residual cast to x's type) without gradients outside the tracer, over one dim C, a multiple of
// 16 up to 64, with weight and bias; the torch ops otherwise.
torch::Tensor AddLayerNorm(const torch::Tensor& x, const torch::Tensor& residual,
                           const std::vector<int64_t>& normalized_shape, const torch::Tensor& weight,
                           const torch::Tensor& bias, double eps);

}  // namespace kernels
}  // namespace rayfusion

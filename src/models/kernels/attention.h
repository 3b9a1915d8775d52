// Per-ray attention's core, softmax(q k^T * scale) v for every ray and head (ray_attention.h), as one op.
// The torch ops run D x D matmuls of (rays * heads) tiny matrices (16 x 8) through batched GEMM: 250-870 ms
// per attention block at 384 x 512 on 2 cores for ~0.1 GFLOP of work. The kernels take one pass over each
// ray's D x C tokens: the vector kernel runs 16 rays at a time, one per lane, for D = 8, 16 or 32 tokens
// with 8 channels per head; the scalar kernel one ray at a time, any shape. Backward: a hand-written kernel
// of each kind that recomputes the weights ray by ray.
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace rayfusion {
namespace kernels {

// Limits of the kernels (their buffers live on the stack): tokens per ray and channels per head.
inline constexpr int64_t kMaxAttentionTokens = 128;
inline constexpr int64_t kMaxAttentionHeadChannels = 64;

// q: B x Dq x P x C, k and v: B x Dk x P x C (P rays; the token layout of RayAttention), C divisible by
// `heads`; key_mask: B x Dk x P bool (false = masked key: score -1e9, as masked_fill) or undefined. Returns
// B x Dq x P x C: per head h, channels [h C/heads, (h+1) C/heads). `dropout` (training only: > 0 drops
// attention weights) runs the torch ops.
// Dispatch: the kernels for CPU tensors outside the tracer within the limits and without dropout, all
// float32 or all bf16 without gradients (bf16 inference: bf16 out, computed in float), float32 with
// gradients where system.cpu_training_kernels is on (autograd function, hand-written backward for q, k, v);
// the torch ops otherwise (kernel_path.h).
torch::Tensor RayAttentionCore(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& key_mask, int64_t heads, double scale, double dropout = 0.0);

}  // namespace kernels
}  // namespace rayfusion

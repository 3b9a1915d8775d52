// Per-ray multi-head attention: each pixel's ray is a sequence of D tokens (one per depth plane) of C
// channels, and tokens attend only within their ray. Tokens come as B x D x P x C (P = h w rays; the
// memory of a ChannelsLast3d volume, volume_layout.h TokenView), so the scores take B P heads D^2 floats
// (D^2 h w), never (D h w)^2. The core is one op (kernels/attention.h): on the CPU, at inference and in
// training, kernels that never materialise the scores; elsewhere torch::matmul + softmax.
#pragma once

#include <torch/torch.h>

namespace rayfusion {

// Sinusoidal encoding of the plane index (Vaswani et al.): D x C, pe[i, 2k] = sin(i / 10000^(2k/C)),
// pe[i, 2k+1] = cos(...).
torch::Tensor PlanePositionalEncoding(int64_t num_planes, int64_t channels, const torch::TensorOptions& options);

// softmax(Q W_Q (K W_K)^T / sqrt(d)) V W_V W_O per ray, `heads` heads of C/heads channels.
class RayAttentionImpl : public torch::nn::Module {
 public:
  RayAttentionImpl(int64_t channels, int64_t heads, double dropout);
  // query: B x Dq x P x C, key/value: B x Dk x P x C; key_mask (optional): B x Dk x P bool, false = masked
  // key (every ray must keep at least one key). Returns B x Dq x P x C (contiguous).
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& key, const torch::Tensor& value,
                        const torch::Tensor& key_mask = {});
  // Bytes the score tensor of one torch-op call takes for N rays of D tokens (the measured memory term).
  int64_t ScoreBytes(int64_t num_rays, int64_t num_tokens) const;

 private:
  int64_t channels_;
  int64_t heads_;
  double dropout_;
  torch::nn::Linear q_proj{nullptr};
  torch::nn::Linear k_proj{nullptr};
  torch::nn::Linear v_proj{nullptr};
  torch::nn::Linear out_proj{nullptr};
};
TORCH_MODULE(RayAttention);

}  // namespace rayfusion

// Per-ray multi-head attention: each pixel's ray is a sequence of D tokens (one per depth plane) of C
// channels, and tokens attend only within their ray. Written with torch::matmul + softmax on tensors shaped
// (rays, heads, D, C/heads), so the scores take rays * heads * D^2 floats (D^2 H W), never (H W)^2.
#pragma once

#include <torch/torch.h>

namespace rayfusion {

// B x C x D x h x w -> (B h w) x D x C (one copy; the ray layout attention needs).
torch::Tensor VolumeToRays(const torch::Tensor& volume);
// Inverse of VolumeToRays.
torch::Tensor RaysToVolume(const torch::Tensor& rays, int64_t B, int64_t h, int64_t w);

// Sinusoidal encoding of the plane index (Vaswani et al.): D x C, pe[i, 2k] = sin(i / 10000^(2k/C)),
// pe[i, 2k+1] = cos(...).
torch::Tensor PlanePositionalEncoding(int64_t num_planes, int64_t channels, const torch::TensorOptions& options);

// softmax(Q W_Q (K W_K)^T / sqrt(d)) V W_V W_O per ray, `heads` heads of C/heads channels.
class RayAttentionImpl : public torch::nn::Module {
 public:
  RayAttentionImpl(int64_t channels, int64_t heads, double dropout);
  // query: N x Dq x C, key/value: N x Dk x C; key_mask (optional): N x Dk bool, false = masked key
  // (every ray must keep at least one key). Returns N x Dq x C.
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& key, const torch::Tensor& value,
                        const torch::Tensor& key_mask = {});
  // Bytes the score tensor of one call takes for N rays of D tokens (the measured memory term).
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

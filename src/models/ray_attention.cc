#include "models/ray_attention.h"

#include <cmath>

#include "core/error.h"
#include "models/cpu_kernels.h"
#include "models/kernel_autograd.h"
#include "models/volume_layout.h"

namespace rayfusion {

torch::Tensor PlanePositionalEncoding(int64_t num_planes, int64_t channels, const torch::TensorOptions& options) {
  const auto f32 = options.dtype(torch::kFloat32);
  const torch::Tensor position = torch::arange(num_planes, f32).unsqueeze(1);          // D x 1
  const torch::Tensor k = torch::arange(0, channels, 2, f32);                           // ceil(C/2)
  const torch::Tensor angle = position * torch::exp(k * (-std::log(10000.0) / static_cast<double>(channels)));
  torch::Tensor pe = torch::zeros({num_planes, channels}, f32);
  using torch::indexing::Slice;
  pe.index_put_({Slice(), Slice(0, torch::indexing::None, 2)}, torch::sin(angle));
  pe.index_put_({Slice(), Slice(1, torch::indexing::None, 2)}, torch::cos(angle).index({Slice(), Slice(0, channels / 2)}));
  return pe.to(options.dtype());
}

RayAttentionImpl::RayAttentionImpl(int64_t channels, int64_t heads, double dropout)
    : channels_(channels), heads_(heads), dropout_(dropout) {
  RAYFUSION_CHECK(heads > 0 && channels % heads == 0, "model.fusion.heads: ", heads,
                  " heads do not divide the ", channels, " channels of the volume");
  q_proj = register_module("q_proj", torch::nn::Linear(channels, channels));
  k_proj = register_module("k_proj", torch::nn::Linear(channels, channels));
  v_proj = register_module("v_proj", torch::nn::Linear(channels, channels));
  out_proj = register_module("out_proj", torch::nn::Linear(channels, channels));
}

torch::Tensor RayAttentionImpl::forward(const torch::Tensor& query, const torch::Tensor& key,
                                        const torch::Tensor& value, const torch::Tensor& key_mask) {
  RAYFUSION_CHECK(query.dim() == 4 && key.dim() == 4 && value.sizes() == key.sizes() && query.size(0) == key.size(0) &&
                      query.size(2) == key.size(2) && query.size(3) == channels_ && key.size(3) == channels_,
                  "ray attention: expected query B x Dq x P x ", channels_, " and key, value B x Dk x P x ", channels_,
                  ", got ", query.sizes(), ", ", key.sizes(), ", ", value.sizes());
  const int64_t B = query.size(0), Dq = query.size(1), P = query.size(2), Dk = key.size(1);
  const int64_t dh = channels_ / heads_;
  const double scale = 1.0 / std::sqrt(static_cast<double>(dh));
  torch::Tensor q = TokenLinear(query, q_proj), k = TokenLinear(key, k_proj), v = TokenLinear(value, v_proj);
  const bool kernel_fits = !(dropout_ > 0.0 && is_training()) && Dq <= kMaxAttentionTokens &&
                           Dk <= kMaxAttentionTokens && dh <= kMaxAttentionHeadChannels;
  if (kernel_fits && UseCpuVolumeInferenceKernel(query)) {
    const torch::Tensor core = RayAttentionCoreCpu(q, k, v, key_mask, heads_, scale);
    q.reset(), k.reset(), v.reset();  // three volumes fewer alive during the output projection
    return TokenLinear(core, out_proj);
  }
  if (kernel_fits && UseCpuTrainingKernel(query))
    return TokenLinear(RayAttentionCoreWithGrad(q, k, v, key_mask, heads_, scale), out_proj);
  // B x L x P x C -> B x P x heads x L x dh: one batch of tiny matrices per ray and head.
  auto split = [&](const torch::Tensor& x, int64_t L) { return x.view({B, L, P, heads_, dh}).permute({0, 2, 3, 1, 4}); };
  torch::Tensor scores = torch::matmul(split(q, Dq), split(k, Dk).transpose(-2, -1)) * scale;  // B P heads Dq Dk
  if (key_mask.defined()) {
    scores = scores.masked_fill(key_mask.logical_not().permute({0, 2, 1}).view({B, P, 1, 1, Dk}), -1e9);
  }
  torch::Tensor attention = torch::softmax(scores, -1);
  if (dropout_ > 0.0 && is_training()) attention = torch::dropout(attention, dropout_, true);
  const torch::Tensor out = torch::matmul(attention, split(v, Dk))  // B P heads Dq dh
                                .permute({0, 3, 1, 2, 4})
                                .reshape({B, Dq, P, channels_});
  return TokenLinear(out, out_proj);
}

int64_t RayAttentionImpl::ScoreBytes(int64_t num_rays, int64_t num_tokens) const {
  return num_rays * heads_ * num_tokens * num_tokens * static_cast<int64_t>(sizeof(float));
}

}  // namespace rayfusion

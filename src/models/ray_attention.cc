#include "models/ray_attention.h"

#include <cmath>

#include "core/error.h"
#include "models/kernels/attention.h"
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
  const int64_t dh = channels_ / heads_;
  const double scale = 1.0 / std::sqrt(static_cast<double>(dh));
  torch::Tensor q = TokenLinear(query, q_proj), k = TokenLinear(key, k_proj), v = TokenLinear(value, v_proj);
  // The core as one op (kernels/attention.h): its kernels at inference and in training, the torch ops
  // otherwise.
  const torch::Tensor core =
      kernels::RayAttentionCore(q, k, v, key_mask, heads_, scale, is_training() ? dropout_ : 0.0);
  q.reset(), k.reset(), v.reset();  // three volumes fewer alive during the output projection
  return TokenLinear(core, out_proj);
}

int64_t RayAttentionImpl::ScoreBytes(int64_t num_rays, int64_t num_tokens) const {
  return num_rays * heads_ * num_tokens * num_tokens * static_cast<int64_t>(sizeof(float));
}

}  // namespace rayfusion

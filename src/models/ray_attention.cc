#include "models/ray_attention.h"

#include <cmath>

#include "core/error.h"

namespace rayfusion {

torch::Tensor VolumeToRays(const torch::Tensor& volume) {
  const int64_t B = volume.size(0), C = volume.size(1), D = volume.size(2);
  return volume.permute({0, 3, 4, 2, 1}).reshape({B * volume.size(3) * volume.size(4), D, C});
}

torch::Tensor RaysToVolume(const torch::Tensor& rays, int64_t B, int64_t h, int64_t w) {
  const int64_t D = rays.size(1), C = rays.size(2);
  return rays.view({B, h, w, D, C}).permute({0, 4, 3, 1, 2}).contiguous();
}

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
  const int64_t N = query.size(0), Dq = query.size(1), Dk = key.size(1);
  const int64_t dh = channels_ / heads_;
  auto split = [&](const torch::Tensor& x, int64_t L) { return x.view({N, L, heads_, dh}).transpose(1, 2); };
  const torch::Tensor q = split(q_proj->forward(query), Dq);  // N x heads x Dq x dh
  const torch::Tensor k = split(k_proj->forward(key), Dk);
  const torch::Tensor v = split(v_proj->forward(value), Dk);
  torch::Tensor scores = torch::matmul(q, k.transpose(-2, -1)) * (1.0 / std::sqrt(static_cast<double>(dh)));
  if (key_mask.defined()) {
    scores = scores.masked_fill(key_mask.logical_not().view({N, 1, 1, Dk}), -1e9);
  }
  torch::Tensor attention = torch::softmax(scores, -1);
  if (dropout_ > 0.0 && is_training()) attention = torch::dropout(attention, dropout_, true);
  const torch::Tensor out = torch::matmul(attention, v).transpose(1, 2).reshape({N, Dq, channels_});
  return out_proj->forward(out);
}

int64_t RayAttentionImpl::ScoreBytes(int64_t num_rays, int64_t num_tokens) const {
  return num_rays * heads_ * num_tokens * num_tokens * static_cast<int64_t>(sizeof(float));
}

}  // namespace rayfusion

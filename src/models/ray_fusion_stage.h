// Names: RayFusion (ray_fusion_stage.h) is the fusion stage F; RayFusionModel (rayfusion_model.h) the whole network.
// F, ray-based fusion (paper), on the current cost volume V_t and the previous fused volume aligned into
// frame t (volume_alignment.h):
//   1. context: `conv_layers` pseudo-3D convs on each volume (separate weights: V_t is a cost volume,
//      the aligned V'_{t-1} an already fused one),
//   2. tokens: every pixel's ray as D tokens of C channels, + sinusoidal encoding of the plane index,
//   3. self-attention per ray on each volume, post-norm residual: SA = LN(F + Attn(F, F, F)),
//   4. cross-attention, query SA_t, key/value SA_{t-1}: CA = SA_t + g * (Attn(SA_t, SA_{t-1}, SA_{t-1}) +
//      W SA_{t-1}) by default (gated, previous_residual below), else the post-norm LN(SA_t + Attn(...)),
//      keys whose aligned voxel is invalid (alignment mask 0) are masked out,
//   5. feed-forward (ffn_channels, 0 = none): out = LN(CA + W2 ELU(W1 CA)); out is V'_t.
// First frame, state.valid false, or a ray with no valid previous voxel: the CA step is skipped for that
// ray (its CA := SA_t), i.e. the single-view path of the paper's "S" rows; the feed-forward still applies
// so both paths produce features in the same space.
#pragma once

#include <torch/torch.h>

#include "models/pseudo3d_conv.h"
#include "models/ray_attention.h"

namespace rayfusion {

class Config;
class OptionBinder;

struct RayFusionOptions {
  int64_t channels = 32;       // C, token width (= model.cost_volume.out_channels)
  int64_t heads = 4;           // attention heads
  int64_t ffn_channels = 128;  // feed-forward hidden width (0 = no feed-forward)
  int64_t conv_layers = 2;     // pseudo-3D context convs per volume
  double dropout = 0.0;        // attention dropout (training only)
  // A same-plane path from the aligned previous ray into the cross-attention's residual: CA_t + W SA_{t-1}
  // (plane i to plane i; alignment puts one 3D point on one plane index in both volumes). Attention that
  // starts near uniform over the 16 planes passes only a ray summary until it has learnt to look at the
  // same plane; this path carries plane-specific depth from the first step (docs/history/real-data-ablations.md).
  bool previous_residual = true;
  // Gated cross-attention: CA = SA_t + g * (Attn(SA_t, SA_{t-1}, SA_{t-1}) [+ W SA_{t-1}]), g a per-channel
  // gate that starts at 0 and no norm after the sum (the feed-forward's norm follows). At initialisation
  // the fused path is then exactly the single-view path (CA := SA_t), so what the previous frame brings is
  // added only as far as training finds it helps, instead of the post-norm residual perturbing every fused
  // ray from the first step (docs/history/real-data-ablations.md: fusion that pays).
  bool gated = true;
  // model.fusion.* and model.cost_volume.out_channels (core/option_binder.h).
  void Bind(OptionBinder& b);
};

class RayFusionImpl : public torch::nn::Module {
 public:
  explicit RayFusionImpl(const RayFusionOptions& options);
  // current: B x C x D x h x w. aligned_previous / previous_mask (B x 1 x D x h x w, 0/1): undefined for
  // the single-view path. Returns V'_t, B x C x D x h x w (ChannelsLast3d). Volumes are taken by value:
  // moved in, each is freed as soon as it has been used (at inference fusion holds the step's peak).
  torch::Tensor forward(torch::Tensor current, torch::Tensor aligned_previous = {},
                        const torch::Tensor& previous_mask = {});
  // Token-level part (steps 2-5) on tokens B x D x P x C (P rays; volume_layout.h TokenView), key_mask
  // B x D x P; exposed for the ray-independence test. Returns B x D x P x C.
  torch::Tensor FuseRays(torch::Tensor current_tokens, torch::Tensor previous_tokens, const torch::Tensor& key_mask);
  const RayFusionOptions& options() const { return options_; }

 private:
  RayFusionOptions options_;
  torch::nn::Sequential current_context{nullptr};
  torch::nn::Sequential previous_context{nullptr};
  RayAttention self_attention{nullptr};           // on V_t's rays
  RayAttention previous_self_attention{nullptr};  // on the aligned V'_{t-1}'s rays
  RayAttention cross_attention{nullptr};
  torch::nn::LayerNorm norm_self{nullptr};
  torch::nn::LayerNorm norm_previous{nullptr};
  torch::nn::LayerNorm norm_cross{nullptr};
  torch::nn::Linear previous_skip{nullptr};  // model.fusion.previous_residual
  torch::Tensor cross_gate;                  // model.fusion.gated: C, zero-initialised
  torch::nn::Linear ffn1{nullptr};
  torch::nn::Linear ffn2{nullptr};
  torch::nn::LayerNorm norm_ffn{nullptr};
};
TORCH_MODULE(RayFusion);

}  // namespace rayfusion

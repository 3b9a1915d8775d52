#include "models/ray_fusion_stage.h"

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "models/kernels/add_layer_norm.h"
#include "models/kernels/kernel_path.h"
#include "models/volume_layout.h"

namespace rayfusion {

namespace F = torch::nn::functional;

namespace {
constexpr int64_t kFfnPlanesPerChunk = 4;  // planes per feed-forward pass at inference

// norm(x + sublayer), one op (kernels/add_layer_norm.h): one pass at inference, the torch ops otherwise.
torch::Tensor AddNorm(torch::nn::LayerNormImpl& norm, const torch::Tensor& x, const torch::Tensor& sublayer) {
  return kernels::AddLayerNorm(x, sublayer, norm.options.normalized_shape(), norm.weight, norm.bias, norm.options.eps());
}

}  // namespace

void RayFusionOptions::Bind(OptionBinder& b) {
  b.Int("model.cost_volume.out_channels", &channels);  // CostVolumeOptions documents it
  b.Int("model.fusion.heads", &heads, "attention heads of ray self- and cross-attention", 1, 64);
  b.Int("model.fusion.ffn_channels", &ffn_channels, "hidden channels of the feed-forward after attention (0 = none)", 0, 4096);
  b.Int("model.fusion.conv_layers", &conv_layers, "3D conv layers applied to both volumes before attention", 0, 16);
  b.Real("model.fusion.dropout", &dropout, "attention dropout probability (training only)", 0.0, 1.0);
  // Both on since 2026-12-17 (docs/history/real-data-ablations.md: fused 26.1 mm against single-view 28.9 on the real walk).
  b.Bool("model.fusion.previous_residual", &previous_residual,
         "add a same-plane linear path from the aligned previous ray (W SA_{t-1}) to the cross-attention's residual");
  b.Bool("model.fusion.gated", &gated,
         "cross-attention as SA_t + g * Attn(...) with a per-channel gate g starting at 0 (no norm after): the "
         "fused path starts as the single-view path and takes from the previous frame what training finds helps");
  RAYFUSION_CHECK(channels % heads == 0, "model.fusion.heads = ", heads,
                  " must divide model.cost_volume.out_channels = ", channels);
}

RayFusionImpl::RayFusionImpl(const RayFusionOptions& options) : options_(options) {
  const int64_t C = options.channels;
  current_context = register_module("current_context", torch::nn::Sequential());
  previous_context = register_module("previous_context", torch::nn::Sequential());
  for (int64_t i = 0; i < options.conv_layers; ++i) {
    current_context->push_back(Pseudo3dConv(C, C));
    previous_context->push_back(Pseudo3dConv(C, C));
  }
  self_attention = register_module("self_attention", RayAttention(C, options.heads, options.dropout));
  previous_self_attention =
      register_module("previous_self_attention", RayAttention(C, options.heads, options.dropout));
  cross_attention = register_module("cross_attention", RayAttention(C, options.heads, options.dropout));
  norm_self = register_module("norm_self", torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})));
  norm_previous = register_module("norm_previous", torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})));
  if (options.gated) {
    cross_gate = register_parameter("cross_gate", torch::zeros({C}));
  } else {
    norm_cross = register_module("norm_cross", torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})));
  }
  if (options.previous_residual) previous_skip = register_module("previous_skip", torch::nn::Linear(C, C));
  if (options.ffn_channels > 0) {
    ffn1 = register_module("ffn1", torch::nn::Linear(C, options.ffn_channels));
    ffn2 = register_module("ffn2", torch::nn::Linear(options.ffn_channels, C));
    norm_ffn = register_module("norm_ffn", torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})));
  }
}

torch::Tensor RayFusionImpl::FuseRays(torch::Tensor current_tokens, torch::Tensor previous_tokens,
                                      const torch::Tensor& key_mask) {
  const int64_t D = current_tokens.size(1), C = current_tokens.size(3);
  const torch::Tensor pe = PlanePositionalEncoding(D, C, current_tokens.options()).view({1, D, 1, C});
  // Each tensor is released once used (.reset()): at inference this keeps about four volumes fewer alive.
  torch::Tensor cur = current_tokens + pe;
  current_tokens.reset();
  torch::Tensor fused = AddNorm(*norm_self, cur, self_attention->forward(cur, cur, cur));
  cur.reset();
  if (previous_tokens.defined()) {
    torch::Tensor prev = previous_tokens + pe;
    previous_tokens.reset();
    torch::Tensor sa_prev = AddNorm(*norm_previous, prev, previous_self_attention->forward(prev, prev, prev));
    prev.reset();
    torch::Tensor ray_has_previous;  // B x 1 x P bool
    torch::Tensor keys = key_mask;
    if (key_mask.defined()) {
      ray_has_previous = key_mask.any(1, /*keepdim=*/true);
      // Rays without any valid key attend to all keys (no NaN) and are replaced by SA_t below.
      keys = key_mask | ray_has_previous.logical_not();
    }
    torch::Tensor update = cross_attention->forward(fused, sa_prev, sa_prev, keys);
    if (!previous_skip.is_empty()) {
      torch::Tensor skip = TokenLinear(sa_prev, previous_skip);
      // Voxels outside the previous frustum carry nothing: their tokens are masked out.
      if (key_mask.defined()) skip = skip * key_mask.unsqueeze(3).to(skip.scalar_type());
      update = update + skip;
    }
    sa_prev.reset();
    torch::Tensor ca = cross_gate.defined() ? fused + update * cross_gate.to(update.scalar_type()).view({1, 1, 1, C})
                                            : AddNorm(*norm_cross, fused, update);
    update.reset();
    fused = ray_has_previous.defined() ? torch::where(ray_has_previous.unsqueeze(3), ca, fused) : ca;
  }
  if (!ffn1.is_empty()) {
    auto ffn = [&](const torch::Tensor& x) {
      return AddNorm(*norm_ffn, x, TokenLinear(TokenLinear(x, ffn1, /*elu=*/true), ffn2));
    };
    if (kernels::InferenceOnlyForm(fused) && D > kFfnPlanesPerChunk) {
      // Inference: a few planes at a time, written back in place. The hidden B x D x P x ffn_channels tensor
      // (96 MiB at 384 x 512) was the largest of the step; per 4 planes it is 24 MiB.
      fused = fused.contiguous();
      for (int64_t d0 = 0; d0 < D; d0 += kFfnPlanesPerChunk) {
        torch::Tensor planes = fused.narrow(1, d0, std::min(kFfnPlanesPerChunk, D - d0));
        planes.copy_(ffn(planes));
      }
    } else {
      fused = ffn(fused);
    }
  }
  return fused;
}

torch::Tensor RayFusionImpl::forward(torch::Tensor current, torch::Tensor aligned_previous,
                                     const torch::Tensor& previous_mask) {
  RAYFUSION_CHECK(current.dim() == 5 && current.size(1) == options_.channels, "ray fusion: expected B x ",
                  options_.channels, " x D x h x w, got ", current.sizes());
  RAYFUSION_CHECK(!aligned_previous.defined() || aligned_previous.sizes() == current.sizes(), "ray fusion: previous volume ",
                  aligned_previous.defined() ? aligned_previous.sizes() : c10::IntArrayRef{}, " does not match the current ",
                  current.sizes());
  const int64_t B = current.size(0), D = current.size(2), h = current.size(3), w = current.size(4);
  torch::Tensor cur = current_context->is_empty() ? current : current_context->forward(current);
  current.reset();
  torch::Tensor previous_tokens, key_mask;
  if (aligned_previous.defined()) {
    torch::Tensor prev = previous_context->is_empty() ? aligned_previous : previous_context->forward(aligned_previous);
    aligned_previous.reset();
    previous_tokens = TokenView(prev);
    prev.reset();
    if (previous_mask.defined()) key_mask = previous_mask.reshape({B, D, h * w}) > 0.5;  // B x D x P
  }
  torch::Tensor tokens = TokenView(cur);
  cur.reset();
  return FromTokenView(FuseRays(std::move(tokens), std::move(previous_tokens), key_mask), h, w);
}

}  // namespace rayfusion

#include "models/nlspn.h"

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "models/compute_precision.h"
#include "models/kernels/nlspn.h"

namespace rayfusion {

void NLSPNOptions::Bind(OptionBinder& b) {
  b.Int("model.spn.iterations", &iterations, "NLSPN propagation iterations (paper/NLSPN: 18)", 0, 1000);
  b.Int("model.spn.channels", &channels, "channels of the shallow 2D convs estimating affinities and offsets", 1, 4096);
  b.Real("model.spn.gamma_init", &gamma_init, "TGASS normaliser gamma, initial value (learnable)", 1e-3, 100.0);
  b.Bool("model.spn.reset_sparse", &reset_sparse, "re-impose the sparse depth at its pixels after every iteration");
  b.Int("model.spn.support_window_px", &support_window_px,
        "keep the refined depth within the range of D_t and the sparse samples over this odd window around each "
        "pixel (0 = off): no pixel extrapolated towards d_min by negative affinities", 0, 255);
  b.Choice("model.spn.guidance", &guidance,
           "what the affinity convs read: normalized (RGB, depth / mean depth, confidence, sparse / mean depth) or plain "
           "(RGB, depth in metres, confidence, sparse depth in metres)",
           {"normalized", "plain"});
  b.Choice("model.spn.confidence", &confidence, "confidence from P_t: max_prob (max_i P_i) or two_plane (mass on planes around D_t)",
           {"max_prob", "two_plane"});
  RAYFUSION_CHECK(support_window_px == 0 || support_window_px % 2 == 1, "model.spn.support_window_px = ",
                  support_window_px, ": use an odd window (or 0 = off)");
}

torch::Tensor ClampToLocalSupport(const torch::Tensor& refined_m, const torch::Tensor& coarse_m,
                                  const torch::Tensor& sparse_depth_m, int64_t window_px) {
  // Bounds only (kernels/nlspn.h): the clamp guards, it teaches nothing.
  const kernels::SupportBounds bounds = kernels::LocalSupportBounds(coarse_m, sparse_depth_m, window_px);
  return torch::clamp(refined_m, bounds.lower_m, bounds.upper_m);  // gradient 1 on the bounds too (ties are common: D'_t = D_t at start)
}

torch::Tensor PlaneConfidence(const torch::Tensor& probabilities, const torch::Tensor& depth_m,
                              const DepthPlanes& planes, const std::string& mode) {
  if (mode == "max_prob") return std::get<0>(probabilities.max(1, /*keepdim=*/true));
  RAYFUSION_CHECK(mode == "two_plane", "model.spn.confidence: unknown '", mode, "'; known: max_prob, two_plane");
  const int64_t D = planes.size();
  const torch::Tensor lower =
      ((depth_m - planes.depth_min_m()) / planes.step_m()).floor().clamp(0, static_cast<double>(D - 2)).to(torch::kLong);
  return probabilities.gather(1, lower) + probabilities.gather(1, lower + 1);
}

NLSPNImpl::NLSPNImpl(const NLSPNOptions& options) : options_(options) {
  const int64_t c = options.channels;
  auto conv = [](int64_t in, int64_t out) {
    return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 3).padding(1));
  };
  // Input: RGB, coarse depth, confidence, sparse depth.
  conv1 = register_module("conv1", conv(6, c));
  conv2 = register_module("conv2", conv(c, c));
  conv_out = register_module("conv_out", conv(c, 24));
  {
    torch::NoGradGuard no_grad;
    conv_out->weight.zero_();
    conv_out->bias.zero_();
  }
  gamma = register_parameter("gamma", torch::full({1}, options.gamma_init));
}

torch::Tensor NLSPNImpl::forward(const torch::Tensor& depth_m, const torch::Tensor& confidence,
                                 const torch::Tensor& rgb, const torch::Tensor& sparse_depth_m) {
  RAYFUSION_CHECK(depth_m.dim() == 4 && depth_m.size(1) == 1, "NLSPN: depth must be B x 1 x H x W, got ", depth_m.sizes());
  // normalized: the depths enter the convs relative to the frame's mean depth (scale-free); plain: metres.
  torch::Tensor features;
  if (options_.guidance == "plain") {
    features = torch::cat({rgb, depth_m, confidence, sparse_depth_m}, 1);
  } else {
    RAYFUSION_CHECK(options_.guidance == "normalized", "model.spn.guidance: unknown '", options_.guidance,
                    "'; known: normalized, plain");
    const torch::Tensor scale = depth_m.mean({1, 2, 3}, true).clamp_min(1e-6).detach();
    features = torch::cat({rgb, depth_m / scale, confidence, sparse_depth_m / scale}, 1);
  }
  // Channels-last: oneDNN runs these full-resolution convs in it directly; on NCHW it reorders every map
  // to its blocked layout and back (384 x 512, fp32: the three convs 90 -> 57 ms forward), and the
  // affinity kernels read the output so. The ReLUs inside the convs at inference (fused_conv.h), else in
  // place: each 52-channel map is ~40 MiB at 384 x 512.
  // bf16 inference: the three convs' activations stay bf16 (compute_precision.h); the same values as
  // casting around each conv (a ReLU commutes with the rounding), without four full-resolution casts.
  torch::Tensor guidance = features.contiguous(at::MemoryFormat::ChannelsLast);
  if (InferenceInBf16(guidance)) guidance = guidance.to(torch::kBFloat16);
  const torch::Tensor hidden = PrecisionConvActivation(
      conv2, PrecisionConvActivation(conv1, guidance, ConvActivation::kRelu), ConvActivation::kRelu);
  const torch::Tensor out = PrecisionConv(conv_out, hidden).to(features.scalar_type());
  // TGASS and the propagation, each one op (kernels/nlspn.h): the kernels on the CPU, the torch ops otherwise.
  kernels::NlspnAffinityMaps a = kernels::NlspnAffinities(out, confidence, gamma);
  last_affinity_ = a.weights.detach();
  torch::Tensor depth = kernels::NlspnPropagate(depth_m, a.weights.narrow(1, 0, 8), a.weights.narrow(1, 8, 1), a.pos_x,
                                                a.pos_y, options_.reset_sparse ? sparse_depth_m : torch::Tensor(),
                                                options_.iterations, a.grid);
  if (options_.support_window_px > 0)
    depth = ClampToLocalSupport(depth, depth_m, sparse_depth_m, options_.support_window_px);
  return depth;
}

}  // namespace rayfusion

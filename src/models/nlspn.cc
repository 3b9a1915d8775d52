#include "models/nlspn.h"

#include <limits>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "models/compute_precision.h"
#include "models/cpu_kernels.h"
#include "models/full_resolution_kernels.h"
#include "models/kernel_autograd.h"

namespace rayfusion {

namespace F = torch::nn::functional;
using torch::indexing::Slice;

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
  RAYFUSION_CHECK(window_px > 0 && window_px % 2 == 1, "support window of ", window_px, " px: must be odd and > 0");
  torch::Tensor lower, upper;
  if (UseCpuKernel(coarse_m) && sparse_depth_m.device().is_cpu()) {  // no gradient: training too
    torch::NoGradGuard no_grad;
    LocalSupportBounds bounds = LocalSupportBoundsCpu(coarse_m.detach(), sparse_depth_m, window_px);
    lower = std::move(bounds.lower_m);
    upper = std::move(bounds.upper_m);
  } else {
    torch::NoGradGuard no_grad;  // bounds only: the clamp guards, it teaches nothing
    const torch::Tensor coarse = coarse_m.detach();
    const torch::Tensor valid = sparse_depth_m > 0;
    const double inf = std::numeric_limits<double>::infinity();
    // The four window maxima (of D_t, the samples, and of their negatives for the minima) as the channels
    // of one pooling, separably: a window x 1 then a 1 x window pass (max is exact either way).
    const torch::Tensor maps = torch::cat({coarse, torch::where(valid, sparse_depth_m, -inf), -coarse,
                                           torch::where(valid, -sparse_depth_m, -inf)}, 1);
    const int64_t r = window_px / 2;
    const torch::Tensor maxima =
        F::max_pool2d(F::max_pool2d(maps, F::MaxPool2dFuncOptions({window_px, 1}).stride(1).padding({r, 0})),
                      F::MaxPool2dFuncOptions({1, window_px}).stride(1).padding({0, r}));
    upper = torch::maximum(maxima.narrow(1, 0, 1), maxima.narrow(1, 1, 1));
    lower = -torch::maximum(maxima.narrow(1, 2, 1), maxima.narrow(1, 3, 1));
  }
  return torch::clamp(refined_m, lower, upper);  // gradient 1 on the bounds too (ties are common: D'_t = D_t at start)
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
  const int64_t B = depth_m.size(0), H = depth_m.size(2), W = depth_m.size(3);
  const auto opts = depth_m.options();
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
  torch::Tensor affinity, centre, pos_x, pos_y, grid;
  auto options_with = [](auto padding) {
    return F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(padding).align_corners(true);
  };
  auto neighbours = [&](const torch::Tensor& image, const F::GridSampleFuncOptions& o) {  // B x 1 x H x W -> B x 8 x H x W
    return F::grid_sample(image, grid, o).view({B, 8, H, W});
  };
  if (UseCpuKernel(depth_m)) {
    NLSPNAffinities a = UseCpuInferenceKernel(depth_m) ? NLSPNAffinitiesCpu(out, confidence, gamma.item<double>())
                                                       : NLSPNAffinitiesWithGrad(out, confidence, gamma);
    affinity = a.weights.narrow(1, 0, 8);
    centre = a.weights.narrow(1, 8, 1);
    pos_x = std::move(a.pos_x);
    pos_y = std::move(a.pos_y);
    last_affinity_ = a.weights.detach();
  } else {
    const torch::Tensor guidance = out.contiguous();  // NCHW: read per channel
    const torch::Tensor offsets = guidance.index({Slice(), Slice(0, 16)}).view({B, 8, 2, H, W});  // (dy, dx)
    const torch::Tensor raw_affinity = guidance.index({Slice(), Slice(16, 24)});
    // Sampling grid of the 8 neighbours at their offsets: B x 8H x W x 2 (x, y normalised, align_corners).
    static const int kDy[8] = {-1, -1, -1, 0, 0, 1, 1, 1};
    static const int kDx[8] = {-1, 0, 1, -1, 1, -1, 0, 1};
    const torch::Tensor base_y = torch::tensor(std::vector<float>(kDy, kDy + 8), opts).view({1, 8, 1, 1});
    const torch::Tensor base_x = torch::tensor(std::vector<float>(kDx, kDx + 8), opts).view({1, 8, 1, 1});
    const torch::Tensor ys = torch::arange(H, opts).view({1, 1, H, 1});
    const torch::Tensor xs = torch::arange(W, opts).view({1, 1, 1, W});
    pos_y = ys + base_y + offsets.select(2, 0);  // B x 8 x H x W
    pos_x = xs + base_x + offsets.select(2, 1);
    const double sx = 2.0 / static_cast<double>(std::max<int64_t>(W - 1, 1));
    const double sy = 2.0 / static_cast<double>(std::max<int64_t>(H - 1, 1));
    grid = torch::stack({pos_x * sx - 1.0, pos_y * sy - 1.0}, -1).view({B, 8 * H, W, 2});
    // TGASS. Outside the image the confidence is 0 (such a neighbour gets no weight).
    affinity = torch::tanh(raw_affinity) / (gamma * 8.0 + 1e-8);
    affinity = affinity * neighbours(confidence, options_with(torch::kZeros));
    const torch::Tensor abs_sum = affinity.abs().sum(1, true).clamp_min(1.0);
    affinity = affinity / abs_sum;
    centre = 1.0 - affinity.sum(1, true);
    last_affinity_ = torch::cat({affinity, centre}, 1).detach();
  }
  // Outside the image the propagated depth is the border's: zeros there would pull every border pixel
  // towards 0 m over the iterations (near-zero depths that blow up iMAE / iRMSE) whenever an offset
  // reaches past the edge.
  const auto border_outside = options_with(torch::kBorder);

  torch::Tensor depth;
  if (UseCpuInferenceKernel(depth_m)) {
    depth = NLSPNPropagateCpu(depth_m, affinity, centre, pos_x, pos_y,
                              options_.reset_sparse ? sparse_depth_m : torch::Tensor(), options_.iterations);
  } else if (UseCpuTrainingKernel(depth_m)) {
    depth = NLSPNPropagateWithGrad(depth_m, affinity, centre, pos_x, pos_y,
                                   options_.reset_sparse ? sparse_depth_m : torch::Tensor(), options_.iterations);
  } else {
    depth = depth_m;
    const torch::Tensor fixed = sparse_depth_m > 0;
    for (int64_t k = 0; k < options_.iterations; ++k) {
      depth = centre * depth + (affinity * neighbours(depth, border_outside)).sum(1, true);
      if (options_.reset_sparse) depth = torch::where(fixed, sparse_depth_m, depth);
    }
  }
  if (options_.support_window_px > 0)
    depth = ClampToLocalSupport(depth, depth_m, sparse_depth_m, options_.support_window_px);
  return depth;
}

}  // namespace rayfusion

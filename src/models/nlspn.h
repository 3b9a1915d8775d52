// H, NLSPN refinement (Park et al. 2020) without a custom op: shallow 2D convs estimate, per pixel, 8
// affinities and 8 offsets (dy, dx) from the regular 3x3 grid; the last conv is zero-initialised so the
// propagation starts as identity. TGASS normalisation: a_n = tanh(raw_n) / (gamma * 8) (gamma learnable),
// scaled by the confidence at the neighbour, divided by max(1, sum |a_n|), centre = 1 - sum a_n. Each of
// the `iterations` steps is depth <- centre * depth + sum_n a_n depth(p + grid_n + offset_n), the taps
// read with bilinear grid_sample (zeros outside), which gives gradients to offsets, affinities and depth.
#pragma once

#include <torch/torch.h>

#include <string>

#include "geometry/depth_planes.h"

namespace rayfusion {

class Config;
class OptionBinder;

struct NLSPNOptions {
  int64_t iterations = 18;           // propagation steps (NLSPN: 18)
  int64_t channels = 52;             // width of the shallow 2D convs
  double gamma_init = 0.5;           // TGASS gamma, initial value
  bool reset_sparse = true;          // re-impose the sparse depth at its pixels after every step
  // What the affinity convs read beside RGB and confidence: "normalized" = depth and sparse depth divided
  // by the frame's mean depth (scale-free), "plain" = both in metres.
  std::string guidance = "normalized";
  std::string confidence = "max_prob";  // max_prob | two_plane
  // The refined depth is kept within what supports it near each pixel: the range of D_t and of the sparse
  // samples over a window of this many pixels (odd; 0 = off). Propagation with negative affinities
  // extrapolates and, over 18 steps, can drive isolated pixels towards d_min (near-zero depths that dominate
  // iMAE / iRMSE) far from anything D_t or the samples say (docs/history/real-data-ablations.md).
  int64_t support_window_px = 17;
  // model.spn.* (core/option_binder.h).
  void Bind(OptionBinder& b);
};

// `refined_m` clamped per pixel to [min, max] of `coarse_m` and of the sparse samples (`sparse_depth_m` > 0)
// over the `window_px` x `window_px` window around it (all B x 1 x H x W). The bounds carry no gradient.
torch::Tensor ClampToLocalSupport(const torch::Tensor& refined_m, const torch::Tensor& coarse_m,
                                  const torch::Tensor& sparse_depth_m, int64_t window_px);

// Confidence of the regressed depth from P_t (B x D x H x W): max_prob = max_i P_i; two_plane = the
// mass on the two planes around depth_m (B x 1 x H x W). Returns B x 1 x H x W in [0, 1].
torch::Tensor PlaneConfidence(const torch::Tensor& probabilities, const torch::Tensor& depth_m,
                              const DepthPlanes& planes, const std::string& mode);

class NLSPNImpl : public torch::nn::Module {
 public:
  explicit NLSPNImpl(const NLSPNOptions& options);
  // depth_m, confidence, sparse_depth_m: B x 1 x H x W; rgb B x 3 x H x W. Returns the refined depth.
  torch::Tensor forward(const torch::Tensor& depth_m, const torch::Tensor& confidence, const torch::Tensor& rgb,
                        const torch::Tensor& sparse_depth_m);
  // The 8 neighbour weights and the centre weight of the last forward (for tests): B x 8 x H x W, B x 1 x H x W.
  const torch::Tensor& last_affinity() const { return last_affinity_; }
  const NLSPNOptions& options() const { return options_; }
  // The zero-initialised conv producing offsets and affinities (tests perturb it).
  torch::nn::Conv2d& output_conv() { return conv_out; }

 private:
  NLSPNOptions options_;
  torch::nn::Conv2d conv1{nullptr};
  torch::nn::Conv2d conv2{nullptr};
  torch::nn::Conv2d conv_out{nullptr};  // 16 offset channels (dy, dx per neighbour) + 8 affinities
  torch::Tensor gamma;
  torch::Tensor last_affinity_;
};
TORCH_MODULE(NLSPN);

}  // namespace rayfusion

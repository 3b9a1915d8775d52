// Training losses of the paper, as torch::nn modules:
//   L = l1_weight * L1(D_t) + ce_weight * CE(P_t) + spn_l1_weight * L1(D'_t)
// All are means over the pixels with valid ground truth (gt > 0); a batch without any valid pixel
// contributes zero (and is reported by `valid_pixels`), never NaN.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

#include "geometry/depth_planes.h"
#include "train/train_options.h"

namespace rayfusion {

// Mean |depth - gt| over pixels with gt > 0. Shapes B x 1 x H x W (or any equal shapes).
class MaskedL1LossImpl : public torch::nn::Module {
 public:
  torch::Tensor forward(const torch::Tensor& depth_m, const torch::Tensor& gt_m);
};
TORCH_MODULE(MaskedL1Loss);

// Soft-label cross-entropy on the plane probabilities (paper): the two planes around the GT depth share
// the mass linearly, weights (1 - a, a) with a = (g - d_i0) / step, the GT clamped to [d_min, d_max];
// mean of -sum_i p_gt(i) log P(i) over pixels with gt > 0.
class SoftLabelCrossEntropyImpl : public torch::nn::Module {
 public:
  explicit SoftLabelCrossEntropyImpl(const DepthPlanes& planes);
  // probabilities: B x D x H x W (softmax over D); gt_m: B x 1 x H x W.
  torch::Tensor forward(const torch::Tensor& probabilities, const torch::Tensor& gt_m);
  // The soft labels, B x D x H x W (zero at invalid pixels): exposed for tests and diagnostics.
  torch::Tensor SoftLabels(const torch::Tensor& gt_m, int64_t num_planes) const;

 private:
  DepthPlanes planes_;
};
TORCH_MODULE(SoftLabelCrossEntropy);

struct LossTerms {
  torch::Tensor total;                    // scalar, differentiable
  std::map<std::string, double> values;   // "l1", "ce", "spn_l1", "total" (detached, for logs)
};

// The combined loss of one frame's outputs.
class RayFusionLossImpl : public torch::nn::Module {
 public:
  RayFusionLossImpl(const DepthPlanes& planes, const LossWeights& weights);
  // `refined_m` undefined (or identical to coarse) when the model has no refinement.
  LossTerms forward(const torch::Tensor& coarse_m, const torch::Tensor& refined_m,
                    const torch::Tensor& probabilities, const torch::Tensor& gt_m, bool has_refinement);

 private:
  LossWeights weights_;
  MaskedL1Loss l1_{nullptr};
  SoftLabelCrossEntropy ce_{nullptr};
};
TORCH_MODULE(RayFusionLoss);

}  // namespace rayfusion

#include "train/losses.h"

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"

namespace rayfusion {

namespace {
// Mean of `per_pixel` over `mask`, 0 when the mask is empty (keeps the graph; no NaN).
torch::Tensor MaskedMean(const torch::Tensor& per_pixel, const torch::Tensor& mask) {
  const torch::Tensor count = mask.sum();
  return (per_pixel * mask).sum() / count.clamp_min(1.0);
}
}  // namespace

torch::Tensor MaskedL1LossImpl::forward(const torch::Tensor& depth_m, const torch::Tensor& gt_m) {
  RAYFUSION_CHECK(depth_m.sizes() == gt_m.sizes(), "L1 loss: depth ", depth_m.sizes(), " and gt ", gt_m.sizes(),
                  " differ in shape");
  const torch::Tensor mask = (gt_m > 0).to(depth_m.dtype());
  return MaskedMean((depth_m - gt_m).abs(), mask);
}

SoftLabelCrossEntropyImpl::SoftLabelCrossEntropyImpl(const DepthPlanes& planes) : planes_(planes) {}

torch::Tensor SoftLabelCrossEntropyImpl::SoftLabels(const torch::Tensor& gt_m, int64_t num_planes) const {
  RAYFUSION_CHECK(num_planes == planes_.size(), "CE loss: probabilities have ", num_planes,
                  " planes, the loss was built for ", planes_.size());
  const torch::Tensor valid = (gt_m > 0).to(gt_m.dtype());
  const torch::Tensor coord =
      ((gt_m.clamp(planes_.depth_min_m(), planes_.depth_max_m()) - planes_.depth_min_m()) / planes_.step_m())
          .clamp(0.0, static_cast<double>(num_planes - 1));
  const torch::Tensor lower = coord.floor().clamp_max(static_cast<double>(num_planes - 1));
  const torch::Tensor upper = (lower + 1).clamp_max(static_cast<double>(num_planes - 1));
  const torch::Tensor w_upper = torch::where(upper > lower, coord - lower, torch::zeros_like(coord));
  const torch::Tensor w_lower = 1.0 - w_upper;
  auto shape = gt_m.sizes().vec();
  shape[1] = num_planes;
  torch::Tensor labels = torch::zeros(shape, gt_m.options());
  labels.scatter_add_(1, lower.to(torch::kLong), w_lower * valid);
  labels.scatter_add_(1, upper.to(torch::kLong), w_upper * valid);
  return labels;
}

torch::Tensor SoftLabelCrossEntropyImpl::forward(const torch::Tensor& probabilities, const torch::Tensor& gt_m) {
  RAYFUSION_CHECK(probabilities.dim() == 4 && gt_m.dim() == 4 && gt_m.size(1) == 1 &&
                      probabilities.size(0) == gt_m.size(0) && probabilities.size(2) == gt_m.size(2) &&
                      probabilities.size(3) == gt_m.size(3),
                  "CE loss: probabilities ", probabilities.sizes(), " and gt ", gt_m.sizes(), " do not match");
  const torch::Tensor labels = SoftLabels(gt_m, probabilities.size(1));
  // Clamp before log: a probability that underflowed to 0 must not produce -inf * 0 = NaN.
  const torch::Tensor per_pixel = -(labels * probabilities.clamp_min(1e-8).log()).sum(1, /*keepdim=*/true);
  return MaskedMean(per_pixel, (gt_m > 0).to(probabilities.dtype()));
}

RayFusionLossImpl::RayFusionLossImpl(const DepthPlanes& planes, const LossWeights& weights) : weights_(weights) {
  l1_ = register_module("l1", MaskedL1Loss());
  ce_ = register_module("ce", SoftLabelCrossEntropy(planes));
}

LossTerms RayFusionLossImpl::forward(const torch::Tensor& coarse_m, const torch::Tensor& refined_m,
                                     const torch::Tensor& probabilities, const torch::Tensor& gt_m,
                                     bool has_refinement) {
  LossTerms out;
  const torch::Tensor l1 = l1_->forward(coarse_m, gt_m);
  const torch::Tensor ce = ce_->forward(probabilities, gt_m);
  out.total = weights_.l1 * l1 + weights_.ce * ce;
  out.values["l1"] = l1.item<double>();
  out.values["ce"] = ce.item<double>();
  if (has_refinement && refined_m.defined()) {
    const torch::Tensor spn = l1_->forward(refined_m, gt_m);
    out.total = out.total + weights_.spn_l1 * spn;
    out.values["spn_l1"] = spn.item<double>();
  }
  out.values["total"] = out.total.item<double>();
  return out;
}

}  // namespace rayfusion

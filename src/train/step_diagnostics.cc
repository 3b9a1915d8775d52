#include "train/step_diagnostics.h"

#include <cmath>

namespace rayfusion {

FrameDiagnostics DiagnoseFrame(const StepOutput& out, const torch::Tensor& gt_m, const DepthPlanes& planes) {
  torch::NoGradGuard no_grad;
  FrameDiagnostics d;
  const torch::Tensor valid = gt_m > 0;
  const double n_valid = std::max<double>(1.0, valid.sum().item<double>());
  auto mean_valid = [&](const torch::Tensor& per_pixel) {
    return per_pixel.masked_select(valid).sum().item<double>() / n_valid;
  };
  if (out.probabilities.defined()) {
    const torch::Tensor p = out.probabilities.detach();
    d.plane_entropy = mean_valid(-(p * p.clamp_min(1e-12).log()).sum(1, /*keepdim=*/true));
  }
  const torch::Tensor coarse = out.coarse_depth_m.detach(), refined = out.depth_m.detach();
  d.coarse_mae_m = mean_valid((coarse - gt_m).abs());
  d.refined_mae_m = mean_valid((refined - gt_m).abs());
  d.floor_share = (refined <= planes.depth_min_m() + 1e-3).to(torch::kFloat64).mean().item<double>();
  d.far_from_coarse_share = ((refined - coarse).abs() > planes.step_m()).to(torch::kFloat64).mean().item<double>();
  return d;
}

std::map<std::string, double> GradientNormsPerStage(const torch::nn::Module& model) {
  std::map<std::string, double> norms;
  for (const auto& child : model.named_children()) {
    double sum_sq = 0;
    bool any = false;
    for (const auto& p : child.value()->parameters()) {
      if (!p.grad().defined()) continue;
      any = true;
      sum_sq += p.grad().to(torch::kFloat64).pow(2).sum().item<double>();
    }
    if (any) norms[child.key()] = std::sqrt(sum_sq);
  }
  return norms;
}

}  // namespace rayfusion

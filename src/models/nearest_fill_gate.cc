#include "models/nearest_fill_gate.h"

#include "core/error.h"
#include "models/cost_volume_builder.h"

namespace rayfusion {

namespace nn = torch::nn;

NearestFillGateImpl::NearestFillGateImpl(const DepthPlanes& planes, const std::string& fill)
    : planes_(planes), fill_(fill) {
  RAYFUSION_CHECK(fill == "nearest" || fill == "neighbours", "nearest-fill gate: fill must be nearest or neighbours, got '",
                  fill, "'");
  conv1 = register_module("conv1", nn::Conv2d(nn::Conv2dOptions(3, 16, 3).padding(1)));
  conv2 = register_module("conv2", nn::Conv2d(nn::Conv2dOptions(16, 1, 3).padding(1)));
  torch::NoGradGuard no_grad;
  conv2->weight.zero_();
  conv2->bias.fill_(kInitialLogit);
}

torch::Tensor NearestFillGateImpl::forward(const torch::Tensor& depth_m, const torch::Tensor& confidence,
                                           const torch::Tensor& sparse_depth_m) {
  RAYFUSION_CHECK(depth_m.dim() == 4 && depth_m.size(1) == 1 && depth_m.sizes() == sparse_depth_m.sizes() &&
                      confidence.sizes() == depth_m.sizes(),
                  "nearest-fill gate: depth ", depth_m.sizes(), ", confidence ", confidence.sizes(), " and sparse depth ",
                  sparse_depth_m.sizes(), " must all be B x 1 x H x W");
  const torch::Tensor prior = SampleFillPrior(sparse_depth_m, fill_).to(depth_m.scalar_type());  // no gradient
  const torch::Tensor nearest_m = prior.narrow(1, 0, 1), distance = prior.narrow(1, 1, 1);
  const torch::Tensor difference = depth_m - nearest_m;
  const torch::Tensor features =
      torch::cat({distance, confidence.to(depth_m.scalar_type()), difference / planes_.step_m()}, 1);
  last_gate_ = torch::sigmoid(conv2->forward(torch::relu(conv1->forward(features))));
  return torch::where(nearest_m > 0, nearest_m + last_gate_ * difference, depth_m);
}

}  // namespace rayfusion

#include "models/depth_regression.h"

#include "core/error.h"
#include "models/kernels/plane_softmax.h"

namespace rayfusion {

torch::Tensor ExpectedDepth(const torch::Tensor& probabilities, const torch::Tensor& plane_depths_m) {
  RAYFUSION_CHECK(probabilities.dim() == 4 && probabilities.size(1) == plane_depths_m.numel(),
                  "regression: probabilities must be B x D x H x W with D = ", plane_depths_m.numel(), ", got ",
                  probabilities.sizes());
  return (probabilities * plane_depths_m.view({1, -1, 1, 1})).sum(1, /*keepdim=*/true);
}

torch::Tensor ShufflePlaneLogits(const torch::Tensor& logits) {
  RAYFUSION_CHECK(logits.dim() == 5 && logits.size(1) == 16, "regression: logits must be B x 16 x D x h x w, got ",
                  logits.sizes());
  const int64_t B = logits.size(0), D = logits.size(2), h = logits.size(3), w = logits.size(4);
  // Plane d owns channels 16 d .. 16 d + 15 of the shuffled tensor.
  return torch::pixel_shuffle(logits.transpose(1, 2).reshape({B, D * 16, h, w}), 4);
}

DepthRegressionImpl::DepthRegressionImpl(int64_t channels, const DepthPlanes& planes) : planes_(planes) {
  conv = register_module("conv", torch::nn::Conv3d(torch::nn::Conv3dOptions(channels, 16, 3).padding(1).bias(false)));
}

DepthRegressionImpl::Output DepthRegressionImpl::forward(const torch::Tensor& volume) {
  // One op (kernels/plane_softmax.h): the conv as a conv2d of the planes and the softmax kernel at
  // inference, the 3D conv and the torch ops otherwise.
  kernels::PlaneSoftmaxMaps s = kernels::PlaneSoftmax(volume, conv, planes_);
  Output out;
  out.probabilities = std::move(s.probabilities);
  out.depth_m = std::move(s.depth_m);
  out.max_probability = std::move(s.max_probability);
  return out;
}

}  // namespace rayfusion

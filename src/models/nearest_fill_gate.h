// A learnt fall-back to nearest fill (not in the paper), between the regression R and the refinement H:
//   D_t <- D_nn + g (D_t - D_nn),   g = sigmoid(conv(distance to the nearest sample, confidence,
//                                                    (D_t - D_nn) / plane step))
// per pixel, D_nn the depth of the nearest sample (NearestSamplePrior), or with fill "neighbours" the
// inverse-distance blend of its Voronoi neighbours' samples (NeighbourSampleFill), which at a tenth of the
// walk's points is 12 % better than nearest fill and so a fall-back worth learning. Far from every sample (a tenth of the
// walk's points: 20-45 px) the cost volume holds nothing and the regression answers worse than nearest fill
// there, biased (docs/history/sparsity.md); the gate learns where to trust it. Its last conv is
// zero-initialised with a bias of kInitialLogit, so a fresh gate passes 95 % of D_t. Where a frame has no
// sample at all, D_t is kept as it is.
#pragma once

#include <torch/torch.h>

#include "geometry/depth_planes.h"

namespace rayfusion {

class NearestFillGateImpl : public torch::nn::Module {
 public:
  static constexpr double kInitialLogit = 3.0;  // sigmoid(3) = 0.95
  // fill: "nearest" | "neighbours" (model.nearest_fill_gate_fill).
  NearestFillGateImpl(const DepthPlanes& planes, const std::string& fill);
  // depth_m (D_t), confidence, sparse_depth_m: B x 1 x H x W. Returns the gated D_t.
  torch::Tensor forward(const torch::Tensor& depth_m, const torch::Tensor& confidence,
                        const torch::Tensor& sparse_depth_m);
  // g of the last forward, B x 1 x H x W (for tests and diagnostics).
  const torch::Tensor& last_gate() const { return last_gate_; }

 private:
  DepthPlanes planes_;
  std::string fill_;
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
  torch::Tensor last_gate_;
};
TORCH_MODULE(NearestFillGate);

}  // namespace rayfusion

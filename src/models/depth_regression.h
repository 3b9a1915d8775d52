// R, regression (paper): one Conv3d turns V'_t into 16 logits per voxel, i.e. D x 16 per 1/4 cell;
// per-plane pixel-shuffle (plane d owns channels 16d..16d+15) gives D x H x W logits; softmax over D
// gives P_t and D_t = sum_i d_i P_t(i).
#pragma once

#include <torch/torch.h>

#include "geometry/depth_planes.h"

namespace rayfusion {

// sum_i d_i P(i): probabilities B x D x H x W, plane depths D -> B x 1 x H x W.
torch::Tensor ExpectedDepth(const torch::Tensor& probabilities, const torch::Tensor& plane_depths_m);

// B x 16 x D x h x w logits -> B x D x 4h x 4w (sub-pixel k = 4 * row + col of the 4x4 block).
torch::Tensor ShufflePlaneLogits(const torch::Tensor& logits);

class DepthRegressionImpl : public torch::nn::Module {
 public:
  DepthRegressionImpl(int64_t channels, const DepthPlanes& planes);
  struct Output {
    torch::Tensor depth_m;        // B x 1 x H x W
    torch::Tensor probabilities;  // B x D x H x W
    torch::Tensor max_probability;  // B x 1 x H x W, max_i P(i), where the inference kernel gave it (else undefined)
  };
  // volume: B x C x D x h x w -> depth and probabilities at 4h x 4w.
  Output forward(const torch::Tensor& volume);

 private:
  DepthPlanes planes_;
  // No bias: a per-channel bias shifts every plane's logit of a sub-pixel equally, which softmax ignores.
  torch::nn::Conv3d conv{nullptr};
};
TORCH_MODULE(DepthRegression);

}  // namespace rayfusion

#include "models/depth_regression.h"

#include <gtest/gtest.h>

namespace rayfusion {
namespace {

TEST(DepthRegression, OneHotProbabilityGivesItsPlaneDepth) {
  const DepthPlanes planes(0.001, 10.0, 16);
  const torch::Tensor depths = planes.DepthsTensor(torch::kFloat32);
  torch::Tensor p = torch::zeros({1, 16, 3, 4});
  p.index_put_({0, 11}, 1.0);
  const torch::Tensor d = ExpectedDepth(p, depths);
  EXPECT_NEAR(d.min().item<float>(), planes.Depth(11), 1e-5);
  EXPECT_NEAR(d.max().item<float>(), planes.Depth(11), 1e-5);
}

TEST(DepthRegression, PlaneOwnsItsSixteenShuffledChannels) {
  // Logit for plane d and sub-pixel k = 4 * row + col: 100 * d + k.
  const int64_t D = 3, h = 2, w = 2;
  torch::Tensor logits = torch::zeros({1, 16, D, h, w});
  for (int64_t k = 0; k < 16; ++k)
    for (int64_t d = 0; d < D; ++d) logits.index_put_({0, k, d}, 100.0 * d + k);
  const torch::Tensor s = ShufflePlaneLogits(logits);
  ASSERT_EQ(s.sizes(), (std::vector<int64_t>{1, D, 8, 8}));
  EXPECT_EQ(s[0][2][5][6].item<float>(), 200.0f + 1 * 4 + 2);  // cell (1, 1), sub-pixel (1, 2)
  EXPECT_EQ(s[0][1][0][3].item<float>(), 100.0f + 3);
}

TEST(DepthRegression, ModuleOutputsDepthInRangeAndNormalisedProbabilities) {
  const DepthPlanes planes(0.5, 6.0, 16);
  DepthRegression regression(8, planes);
  const auto out = regression->forward(torch::randn({2, 8, 16, 3, 5}));
  EXPECT_EQ(out.probabilities.sizes(), (std::vector<int64_t>{2, 16, 12, 20}));
  EXPECT_EQ(out.depth_m.sizes(), (std::vector<int64_t>{2, 1, 12, 20}));
  EXPECT_LT((out.probabilities.sum(1) - 1).abs().max().item<float>(), 1e-5);
  EXPECT_GE(out.depth_m.min().item<float>(), 0.5f);
  EXPECT_LE(out.depth_m.max().item<float>(), 6.0f);
}

}  // namespace
}  // namespace rayfusion

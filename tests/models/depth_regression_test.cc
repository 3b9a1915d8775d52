#include "models/depth_regression.h"

#include <gtest/gtest.h>

#include <limits>

#include "core/error.h"
#include "core/system_info.h"
#include "models/compute_precision.h"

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

// Inference runs the plane softmax kernel (kernels/plane_softmax.h): the torch ops' probabilities and
// depth, for two batches and D = 16 and 5 planes.
TEST(DepthRegression, InferenceKernelMatchesTheTorchOps) {
  torch::manual_seed(4);
  for (int64_t D : {16, 5}) {
    const DepthPlanes planes(0.5, 6.0, D);
    DepthRegression regression(8, planes);
    const torch::Tensor volume = torch::randn({2, 8, D, 3, 5}) * 3;
    const auto reference = regression->forward(volume);  // gradients on: the torch ops
    ASSERT_TRUE(reference.probabilities.requires_grad());
    torch::InferenceMode guard;
    const auto fast = regression->forward(volume);
    EXPECT_LT((fast.probabilities - reference.probabilities).abs().max().item<float>(), 1e-6f) << D;
    EXPECT_LT((fast.depth_m - reference.depth_m).abs().max().item<float>(), 1e-5f) << D;
    EXPECT_FALSE(reference.max_probability.defined());
    EXPECT_TRUE(torch::equal(fast.max_probability, std::get<0>(fast.probabilities.max(1, true)))) << D;
  }
}

// The module in bf16 inference (the regression conv's output stays bf16, the kernel reads it so) stays
// close to fp32.
TEST(DepthRegression, Bf16InferenceStaysCloseToFp32) {
  torch::manual_seed(6);
  if (GetSystemInfo().bf16 == "no") GTEST_SKIP() << "no AVX-512: no bf16 inference to compare";
  const DepthPlanes planes(0.5, 6.0, 16);
  DepthRegression regression(8, planes);
  const torch::Tensor volume = torch::randn({1, 8, 16, 6, 7}).contiguous(at::MemoryFormat::ChannelsLast3d);
  torch::InferenceMode guard;
  const auto fp32 = regression->forward(volume);
  ComputePrecisionGuard bf16(ComputePrecision::kBf16);
  const auto in_bf16 = regression->forward(volume);
  EXPECT_LT((in_bf16.depth_m - fp32.depth_m).abs().max().item<float>(), 0.05f);
}

}  // namespace
}  // namespace rayfusion

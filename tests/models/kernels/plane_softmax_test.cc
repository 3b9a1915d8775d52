#include "models/kernels/plane_softmax.h"

#include <gtest/gtest.h>

#include <limits>

#include "core/error.h"
#include "support/kernel_paths_test_util.h"

namespace rayfusion {
namespace kernels {
namespace {

using test::AllPaths;
using test::Near;

// The regression head on the three paths (inference; with gradients every path runs the torch ops): the
// same probabilities and depth for two batches and D = 16 and 5 planes; max_probability, from the kernels
// only, is the probabilities' maximum.
TEST(PlaneSoftmaxKernels, AllPathsAgree) {
  torch::manual_seed(4);
  for (int64_t D : {16, 5}) {
    const DepthPlanes planes(0.5, 6.0, D);
    torch::nn::Conv3d conv(torch::nn::Conv3dOptions(8, 16, 3).padding(1).bias(false));
    const torch::Tensor volume = torch::randn({2, 8, D, 3, 5}) * 3;
    std::vector<PlaneSoftmaxMaps> runs;
    for (KernelPath path : AllPaths()) {
      testing::ForceKernelPath force(path);
      torch::NoGradGuard no_grad;
      runs.push_back(PlaneSoftmax(volume, conv, planes));
    }
    for (size_t p = 0; p < 2; ++p) {
      EXPECT_TRUE(Near(runs[p].probabilities, runs[2].probabilities, 1e-6)) << KernelPathName(AllPaths()[p]) << " " << D;
      EXPECT_TRUE(Near(runs[p].depth_m, runs[2].depth_m, 1e-5)) << KernelPathName(AllPaths()[p]) << " " << D;
      EXPECT_TRUE(torch::equal(runs[p].max_probability, std::get<0>(runs[p].probabilities.max(1, true))));
    }
    EXPECT_TRUE(Near(runs[0].probabilities, runs[1].probabilities, 1e-6));
    EXPECT_FALSE(runs[2].max_probability.defined());
    const PlaneSoftmaxMaps with_grad = PlaneSoftmax(volume, conv, planes);
    EXPECT_TRUE(with_grad.probabilities.requires_grad());
    EXPECT_TRUE(Near(with_grad.probabilities.detach(), runs[2].probabilities, 0.0));
  }
}

// The kernel on taps, on both kernel paths: a NaN tap poisons its pixel on the planes that read it (taps of
// B D = 4 planes, batch 1, 2 x 3 cells: sub-pixel 5, the plane-2 centre tap (channel 16 + 5) of cell (1, 0));
// bf16 taps give exactly the float taps' result on the same rounded values, in float outputs.
TEST(PlaneSoftmaxKernels, KernelOnTapsNanAndBf16) {
  torch::manual_seed(6);
  torch::Tensor taps = torch::randn({4, 48, 2, 3});
  taps[2][16 + 5][1][0] = std::numeric_limits<float>::quiet_NaN();
  const torch::Tensor bf16_taps = (torch::randn({2 * 5, 48, 3, 4}) * 3).to(torch::kBFloat16);
  const torch::Tensor depths = torch::linspace(1, 5, 5);
  std::vector<PlaneSoftmaxMaps> float_runs;
  for (KernelPath path : {KernelPath::kVector, KernelPath::kScalar}) {
    testing::ForceKernelPath force(path);
    const PlaneSoftmaxMaps s = testing::PlaneSoftmaxFromTaps(taps, 1, torch::linspace(1, 4, 4));
    const torch::Tensor nan = s.depth_m.isnan();
    EXPECT_EQ(nan.sum().item<int64_t>(), 1) << KernelPathName(path);
    EXPECT_TRUE(nan[0][0][5][1].item<bool>());
    EXPECT_EQ(s.probabilities.isnan().sum().item<int64_t>(), 4);
    EXPECT_THROW(testing::PlaneSoftmaxFromTaps(taps, 3, torch::linspace(1, 4, 4)), Error);
    const PlaneSoftmaxMaps from_bf16 = testing::PlaneSoftmaxFromTaps(bf16_taps, 2, depths);
    const PlaneSoftmaxMaps from_float = testing::PlaneSoftmaxFromTaps(bf16_taps.to(torch::kFloat32), 2, depths);
    EXPECT_EQ(from_bf16.probabilities.scalar_type(), torch::kFloat32);
    EXPECT_TRUE(torch::equal(from_bf16.probabilities, from_float.probabilities));
    EXPECT_TRUE(torch::equal(from_bf16.depth_m, from_float.depth_m));
    EXPECT_TRUE(torch::equal(from_bf16.max_probability, from_float.max_probability));
    float_runs.push_back(from_float);
  }
  EXPECT_TRUE(Near(float_runs[0].probabilities, float_runs[1].probabilities, 1e-6));
  EXPECT_TRUE(Near(float_runs[0].depth_m, float_runs[1].depth_m, 1e-5));
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion

#include "train/step_diagnostics.h"

#include <gtest/gtest.h>

#include <cmath>

namespace rayfusion {
namespace {

TEST(StepDiagnostics, EntropyCollapseAndDistanceFromTheRegression) {
  const DepthPlanes planes(0.5, 4.5, 5);  // planes 0.5, 1.5, ..., 4.5 m, step 1 m
  StepOutput out;
  out.probabilities = torch::full({1, 5, 2, 2}, 0.2);  // uniform: entropy log 5
  out.coarse_depth_m = torch::full({1, 1, 2, 2}, 2.0);
  // One pixel collapsed to d_min, one 1.5 m (more than a plane step) from the regression, two close.
  out.depth_m = torch::tensor({0.5, 3.5, 2.2, 2.0}).view({1, 1, 2, 2});
  const torch::Tensor gt = torch::tensor({2.0, 0.0, 2.0, 2.5}).view({1, 1, 2, 2});  // one pixel without GT
  const FrameDiagnostics d = DiagnoseFrame(out, gt, planes);
  EXPECT_NEAR(d.plane_entropy, std::log(5.0), 1e-6);
  EXPECT_NEAR(d.coarse_mae_m, (0.0 + 0.0 + 0.5) / 3.0, 1e-6);
  EXPECT_NEAR(d.refined_mae_m, (1.5 + 0.2 + 0.5) / 3.0, 1e-6);
  EXPECT_DOUBLE_EQ(d.floor_share, 0.25);
  EXPECT_DOUBLE_EQ(d.far_from_coarse_share, 0.5);
}

TEST(StepDiagnostics, GradientNormPerChildModule) {
  struct Net : torch::nn::Module {
    Net() {
      a = register_module("a", torch::nn::Linear(2, 1));
      b = register_module("b", torch::nn::Linear(2, 1));
    }
    torch::nn::Linear a{nullptr}, b{nullptr};
  } net;
  {
    torch::NoGradGuard no_grad;
    net.a->weight.fill_(1.0);
    net.a->bias.fill_(0.0);
  }
  // d/dw (w . x + b) = x = (3, 4), d/db = 1: norm sqrt(9 + 16 + 1); `b` never ran, so it has no gradient.
  net.a->forward(torch::tensor({{3.0f, 4.0f}})).sum().backward();
  const auto norms = GradientNormsPerStage(net);
  ASSERT_EQ(norms.size(), 1u);
  EXPECT_NEAR(norms.at("a"), std::sqrt(26.0), 1e-5);
}

}  // namespace
}  // namespace rayfusion

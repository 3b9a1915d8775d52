#include "models/nearest_fill_gate.h"

#include <gtest/gtest.h>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "models/model_registry.h"

namespace rayfusion {
namespace {

TEST(NearestFillGate, FreshGatePassesNinetyFivePercentOfTheRegressedDepth) {
  const DepthPlanes planes(0.1, 10.0, 16);
  NearestFillGate gate(planes, "nearest");
  torch::Tensor sparse = torch::zeros({1, 1, 6, 8});
  sparse[0][0][1][1] = 2.0f;  // nearest sample of the left half
  sparse[0][0][4][7] = 5.0f;  // of the right half
  const torch::Tensor depth = torch::full({1, 1, 6, 8}, 3.0f);
  const torch::Tensor out = gate->forward(depth, torch::full({1, 1, 6, 8}, 0.5f), sparse);
  const double g = 1.0 / (1.0 + std::exp(-NearestFillGateImpl::kInitialLogit));
  EXPECT_NEAR(out[0][0][1][0].item<float>(), 2.0 + g * 1.0, 1e-5);
  EXPECT_NEAR(out[0][0][5][7].item<float>(), 5.0 - g * 2.0, 1e-5);
  EXPECT_NEAR(gate->last_gate().min().item<float>(), g, 1e-6);
  // A frame without samples keeps D_t.
  EXPECT_TRUE(gate->forward(depth, torch::full({1, 1, 6, 8}, 0.5f), torch::zeros({1, 1, 6, 8})).equal(depth));
  EXPECT_THROW(gate->forward(depth, depth, torch::zeros({1, 1, 6, 7})), Error);
}

TEST(NearestFillGate, LearnsToFallBackWhereTheRegressionIsWrong) {
  // The regression is 1 m off everywhere, nearest fill is right: a few steps of SGD close the gate.
  const DepthPlanes planes(0.1, 10.0, 16);
  NearestFillGate gate(planes, "nearest");
  torch::Tensor sparse = torch::zeros({1, 1, 8, 8});
  sparse[0][0][0][0] = 4.0f;
  const torch::Tensor gt = torch::full({1, 1, 8, 8}, 4.0f), depth = torch::full({1, 1, 8, 8}, 5.0f);
  const torch::Tensor confidence = torch::full({1, 1, 8, 8}, 0.3f);
  torch::optim::SGD sgd(gate->parameters(), torch::optim::SGDOptions(10.0));
  const double before = (gate->forward(depth, confidence, sparse) - gt).abs().mean().item<double>();
  for (int i = 0; i < 50; ++i) {
    sgd.zero_grad();
    (gate->forward(depth, confidence, sparse) - gt).abs().mean().backward();
    sgd.step();
  }
  const double after = (gate->forward(depth, confidence, sparse) - gt).abs().mean().item<double>();
  EXPECT_GT(before, 0.9);
  EXPECT_LT(after, 0.5 * before);
}

TEST(NearestFillGate, ModelOptionAddsTheGateBeforeTheRefinement) {
  Config cfg = DefaultConfig();
  cfg.Set("model.name", "rayfusion");
  const DepthVideoModel plain = BuildModel(cfg);
  cfg.MergeOverrides({"model.nearest_fill_gate=true"});
  const DepthVideoModel gated = BuildModel(cfg);
  EXPECT_EQ(gated->ParameterCounts().at("total") - plain->ParameterCounts().at("total"), 3 * 16 * 9 + 16 + 16 * 9 + 1);
  torch::manual_seed(3);
  StepInput in;
  in.rgb = torch::rand({1, 3, 16, 24});
  in.sparse_depth_m = torch::where(torch::rand({1, 1, 16, 24}) < 0.05, torch::full({1, 1, 16, 24}, 2.0f),
                                   torch::zeros({1, 1, 16, 24}));
  in.sparse_depth_m[0][0][0][0] = 2.0f;
  in.K = torch::tensor({{20.0, 0.0, 12.0}, {0.0, 20.0, 8.0}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  in.cam_to_world = torch::eye(4).unsqueeze(0);
  const StepOutput out = gated->Step(in, {});
  (out.depth_m.mean() + out.coarse_depth_m.mean()).backward();
  int with_gradient = 0;
  for (const auto& p : gated->named_parameters())
    if (p.key().rfind("nearest_fill_gate.", 0) == 0 && p.value().grad().defined() &&
        p.value().grad().abs().sum().item<double>() > 0)
      ++with_gradient;
  EXPECT_EQ(with_gradient, 2) << "conv2's weight and bias (conv1's gradient is zero while conv2 is)";
}

TEST(NearestFillGate, NeighboursFillFallsBackToTheBlendOfTheSurroundingSamples) {
  const DepthPlanes planes(0.1, 10.0, 16);
  NearestFillGate gate(planes, "neighbours");
  torch::Tensor sparse = torch::zeros({1, 1, 1, 9});
  sparse[0][0][0][0] = 2.0f;
  sparse[0][0][0][8] = 4.0f;
  const torch::Tensor depth = torch::full({1, 1, 1, 9}, 3.5f);
  const torch::Tensor out = gate->forward(depth, torch::full({1, 1, 1, 9}, 0.5f), sparse);
  const double g = 1.0 / (1.0 + std::exp(-NearestFillGateImpl::kInitialLogit));
  // Half-way the fill is 3 m (nearest fill would be 2 or 4).
  EXPECT_NEAR(out[0][0][0][4].item<float>(), 3.0 + g * 0.5, 1e-5);
  EXPECT_THROW(NearestFillGate(planes, "bilinear"), Error);
  Config cfg = DefaultConfig();
  cfg.Set("model.name", "rayfusion");
  EXPECT_THROW(
      {
        cfg.MergeOverrides({"model.nearest_fill_gate=true", "model.nearest_fill_gate_fill=bilinear"});
        BuildModel(cfg);
      },
      Error);
}

}  // namespace
}  // namespace rayfusion

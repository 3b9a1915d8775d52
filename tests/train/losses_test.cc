#include "train/losses.h"

#include <gtest/gtest.h>

#include <cmath>

namespace rayfusion {
namespace {

const DepthPlanes kPlanes(1.0, 4.0, 4);  // planes at 1, 2, 3, 4 m, step 1 m

torch::Tensor Gt(std::vector<float> values) {
  return torch::tensor(values).view({1, 1, 1, static_cast<int64_t>(values.size())});
}

TEST(SoftLabelCrossEntropy, LabelsOnAndBetweenPlanes) {
  SoftLabelCrossEntropy ce(kPlanes);
  const auto labels = ce->SoftLabels(Gt({3.0f, 2.25f, 0.0f, 9.0f, 0.5f}), 4);
  // Exactly on plane 2.
  EXPECT_FLOAT_EQ(labels[0][2][0][0].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(labels[0][3][0][0].item<float>(), 0.0f);
  // Between planes 1 and 2: 0.75 / 0.25.
  EXPECT_FLOAT_EQ(labels[0][1][0][1].item<float>(), 0.75f);
  EXPECT_FLOAT_EQ(labels[0][2][0][1].item<float>(), 0.25f);
  // Invalid GT: no mass.
  EXPECT_FLOAT_EQ(labels.select(3, 2).sum().item<float>(), 0.0f);
  // Beyond d_max clamps to the last plane, below d_min to the first.
  EXPECT_FLOAT_EQ(labels[0][3][0][3].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(labels[0][0][0][4].item<float>(), 1.0f);
}

TEST(SoftLabelCrossEntropy, HandComputedValue) {
  SoftLabelCrossEntropy ce(kPlanes);
  // One pixel, GT 2.25 m -> labels (0, .75, .25, 0); P = (.1, .6, .2, .1).
  const auto P = torch::tensor({0.1f, 0.6f, 0.2f, 0.1f}).view({1, 4, 1, 1});
  const double expected = -(0.75 * std::log(0.6) + 0.25 * std::log(0.2));
  EXPECT_NEAR(ce->forward(P, Gt({2.25f})).item<double>(), expected, 1e-6);
  // An invalid pixel beside it does not change the mean.
  const auto P2 = torch::cat({P, P}, 3);
  EXPECT_NEAR(ce->forward(P2, Gt({2.25f, 0.0f})).item<double>(), expected, 1e-6);
}

TEST(SoftLabelCrossEntropy, ZeroProbabilityGivesFiniteLossAndNoValidPixelsGivesZero) {
  SoftLabelCrossEntropy ce(kPlanes);
  const auto P = torch::tensor({1.0f, 0.0f, 0.0f, 0.0f}).view({1, 4, 1, 1});
  EXPECT_TRUE(std::isfinite(ce->forward(P, Gt({3.0f})).item<float>()));
  EXPECT_FLOAT_EQ(ce->forward(P, Gt({0.0f})).item<float>(), 0.0f);
}

TEST(MaskedL1Loss, HandComputedValueAndGradient) {
  MaskedL1Loss l1;
  auto depth = torch::tensor({1.0f, 2.0f, 5.0f}).view({1, 1, 1, 3}).requires_grad_(true);
  const auto loss = l1->forward(depth, Gt({1.5f, 0.0f, 3.0f}));
  EXPECT_NEAR(loss.item<float>(), (0.5 + 2.0) / 2.0, 1e-6);
  loss.backward();
  EXPECT_FLOAT_EQ(depth.grad()[0][0][0][0].item<float>(), -0.5f);
  EXPECT_FLOAT_EQ(depth.grad()[0][0][0][1].item<float>(), 0.0f);  // invalid GT gets no gradient
  EXPECT_FLOAT_EQ(depth.grad()[0][0][0][2].item<float>(), 0.5f);
}

TEST(RayFusionLoss, CombinesWeightedTerms) {
  LossWeights w;
  w.l1 = 2.0;
  w.ce = 0.5;
  w.spn_l1 = 3.0;
  RayFusionLoss loss(kPlanes, w);
  const auto P = torch::tensor({0.1f, 0.6f, 0.2f, 0.1f}).view({1, 4, 1, 1});
  const auto coarse = torch::full({1, 1, 1, 1}, 2.0f);
  const auto refined = torch::full({1, 1, 1, 1}, 2.5f);
  const auto terms = loss->forward(coarse, refined, P, Gt({2.25f}), true);
  const double ce = -(0.75 * std::log(0.6) + 0.25 * std::log(0.2));
  EXPECT_NEAR(terms.values.at("l1"), 0.25, 1e-6);
  EXPECT_NEAR(terms.values.at("spn_l1"), 0.25, 1e-6);
  EXPECT_NEAR(terms.total.item<double>(), 2.0 * 0.25 + 0.5 * ce + 3.0 * 0.25, 1e-5);
  const auto no_spn = loss->forward(coarse, refined, P, Gt({2.25f}), false);
  EXPECT_EQ(no_spn.values.count("spn_l1"), 0u);
}

}  // namespace
}  // namespace rayfusion

#include "models/nlspn.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <limits>

#include "core/error.h"
#include "models/kernels/kernel_path.h"
#include "support/nlspn_test_util.h"

namespace rayfusion {
namespace {

TEST(NLSPN, IdentityAtInitialisation) {
  torch::manual_seed(5);
  for (bool reset : {false, true}) {
    NLSPNOptions o;
    o.reset_sparse = reset;
    NLSPN spn(o);
    const torch::Tensor depth = torch::rand({2, 1, 12, 17}) * 5 + 0.5;
    torch::Tensor sparse = torch::zeros({2, 1, 12, 17});
    sparse[0][0][3][4] = 1.25;
    sparse[1][0][10][16] = 4.0;
    const torch::Tensor out = spn->forward(depth, torch::rand({2, 1, 12, 17}), torch::rand({2, 3, 12, 17}), sparse);
    const torch::Tensor free = sparse == 0;
    EXPECT_EQ((out - depth).abs().masked_select(free).max().item<float>(), 0.0f) << reset;
    if (reset) {
      EXPECT_TRUE(out.masked_select(~free).equal(sparse.masked_select(~free)));
    }
    EXPECT_EQ(spn->last_affinity().index({torch::indexing::Slice(), 8}).min().item<float>(), 1.0f);
  }
}

TEST(NLSPN, OffsetsPastTheImageEdgeDoNotPullBorderDepthsToZero) {
  NLSPNOptions o;
  NLSPN spn(o);
  {
    torch::NoGradGuard no_grad;
    // Every neighbour half a pixel further out and a strong affinity: border pixels sample past the edge.
    torch::Tensor bias = spn->named_parameters()["conv_out.bias"];
    bias.index_put_({torch::indexing::Slice(0, 16)}, 0.5);
    bias.index_put_({torch::indexing::Slice(16, 24)}, 2.0);
  }
  const torch::Tensor depth = torch::full({1, 1, 10, 12}, 3.0);
  const torch::Tensor out =
      spn->forward(depth, torch::ones({1, 1, 10, 12}), torch::rand({1, 3, 10, 12}), torch::zeros({1, 1, 10, 12}));
  // A constant depth is a fixed point of the propagation, at the border as inside.
  EXPECT_LT((out - 3.0).abs().max().item<float>(), 1e-4);
}

TEST(NLSPN, InferenceKernelMatchesTheTorchOps) {
  torch::manual_seed(9);
  for (int iterations : {1, 2, 18})
  for (bool reset : {false, true}) {
    NLSPNOptions o;
    o.reset_sparse = reset;
    o.iterations = iterations;
    NLSPN spn(o);
    {
      torch::NoGradGuard no_grad;
      for (auto& p : spn->parameters()) p.copy_(torch::randn_like(p) * 0.3);  // offsets up to a few pixels
    }
    const torch::Tensor depth = torch::rand({2, 1, 13, 18}) * 5 + 0.5;
    const torch::Tensor sparse = torch::where(torch::rand({2, 1, 13, 18}) < 0.1, torch::rand({2, 1, 13, 18}) * 5 + 0.5,
                                              torch::zeros({2, 1, 13, 18}));
    const torch::Tensor conf = torch::rand({2, 1, 13, 18}), rgb = torch::rand({2, 3, 13, 18});
    torch::Tensor reference;
    {
      kernels::CpuTrainingKernelsGuard torch_ops(false);
      reference = spn->forward(depth, conf, rgb, sparse);  // gradients on, training kernels off: torch ops
    }
    const torch::Tensor reference_affinity = spn->last_affinity().clone();
    ASSERT_TRUE(reference.requires_grad());
    torch::InferenceMode guard;
    const torch::Tensor fast = spn->forward(depth, conf, rgb, sparse);
    // The affinity kernel's weights (kernels/nlspn.h), the centre's included.
    ASSERT_EQ(spn->last_affinity().sizes(), reference_affinity.sizes());
    EXPECT_LT((spn->last_affinity() - reference_affinity).abs().max().item<float>(), 1e-5f);
    // Relative: with these random weights 18 steps amplify the depth up to ~1000 m (the propagation is not
    // contractive), and float rounding grows with it (measured: 8e-4 m absolute at 1243 m).
    const float scale = 1.0f + reference.abs().max().item<float>();
    EXPECT_LT((fast - reference.detach()).abs().max().item<float>(), 1e-5f * scale) << reset << " " << iterations;
  }
}

// Training through the propagation kernel (kernels/nlspn.h) gives the torch ops' output and gradients
// for every parameter (offsets, affinities, gamma) and for the input depth and confidence.
TEST(NLSPN, TrainingKernelGradientsMatchTheTorchOps) {
  torch::manual_seed(11);
  // gamma: random (the 0.1 x randn below), 0.02 (sum |a| > 1 at every pixel: the normalised branch, where
  // gamma's true gradient is 0) and 20 (sum |a| < 1: the weights stay tanh / (8 gamma) times the confidence).
  for (double gamma : {0.0, 0.02, 20.0})
  for (int iterations : {1, 3, 18})
  for (bool reset : {false, true}) {
    // Fixed gammas over one step: with all |a| normalised, 18 steps of these random affinities amplify
    // float rounding past the tolerance (measured: 2e-6 after 1 step, 2e-4 after 12) in either path.
    if (gamma != 0.0 && iterations != 1) continue;
    NLSPNOptions o;
    o.channels = 40;  // the width these random weights were drawn for (the default became the config's 52)
    o.reset_sparse = reset;
    o.iterations = iterations;
    NLSPN spn(o);
    {
      torch::NoGradGuard no_grad;
      for (auto& p : spn->parameters()) p.copy_(torch::randn_like(p) * 0.1);  // offsets of a pixel or so
      if (gamma != 0.0) spn->named_parameters()["gamma"].fill_(gamma);
    }
    const torch::Tensor depth0 = torch::rand({2, 1, 13, 18}) * 5 + 0.5;
    const torch::Tensor sparse = torch::where(torch::rand({2, 1, 13, 18}) < 0.1, torch::rand({2, 1, 13, 18}) * 5 + 0.5,
                                              torch::zeros({2, 1, 13, 18}));
    const torch::Tensor conf0 = torch::rand({2, 1, 13, 18}), rgb = torch::rand({2, 3, 13, 18});
    const torch::Tensor upstream = torch::randn({2, 1, 13, 18});
    auto run = [&](bool kernels) {
      kernels::CpuTrainingKernelsGuard guard(kernels);
      return testing::NlspnOutputAndGrads(spn, depth0, conf0, rgb, sparse, upstream);
    };
    const auto reference = run(false), kernel = run(true);
    ASSERT_EQ(reference.size(), kernel.size());
    for (size_t i = 0; i < reference.size(); ++i) {
      const double scale = 1.0 + reference[i].abs().max().item<double>();
      EXPECT_LT((kernel[i] - reference[i]).abs().max().item<double>(), 2e-4 * scale)
          << "tensor " << i << " (0 output, 1 depth grad, 2 confidence grad, then parameters), reset " << reset
          << ", " << iterations << " iterations, gamma " << gamma;
    }
    EXPECT_GT(reference[1].abs().max().item<double>(), 1e-3);  // gradients that are compared are not zero
  }
}

TEST(NLSPN, TrainedAffinitiesAreNormalisedAndSmoothDepth) {
  torch::manual_seed(6);
  NLSPNOptions o;
  o.reset_sparse = false;
  NLSPN spn(o);
  {
    torch::NoGradGuard no_grad;
    spn->output_conv()->weight.normal_(0.0, 0.5);
  }
  const torch::Tensor depth = torch::rand({1, 1, 16, 16}) * 4 + 1;
  const torch::Tensor out = spn->forward(depth, torch::ones({1, 1, 16, 16}), torch::rand({1, 3, 16, 16}),
                                         torch::zeros({1, 1, 16, 16}));
  const torch::Tensor neighbours = spn->last_affinity().index({torch::indexing::Slice(), torch::indexing::Slice(0, 8)});
  EXPECT_LE(neighbours.abs().sum(1).max().item<float>(), 1.0f + 1e-5);
  EXPECT_TRUE(torch::isfinite(out).all().item<bool>());
  EXPECT_GT((out - depth).abs().max().item<float>(), 1e-4);
}

TEST(PlaneConfidence, MaxProbAndTwoPlane) {
  const DepthPlanes planes(0.0, 3.0, 4);  // step 1 m
  torch::Tensor p = torch::zeros({1, 4, 1, 1});
  p[0][1][0][0] = 0.6;
  p[0][2][0][0] = 0.3;
  p[0][3][0][0] = 0.1;
  const torch::Tensor depth = torch::full({1, 1, 1, 1}, 1.6);
  EXPECT_NEAR(PlaneConfidence(p, depth, planes, "max_prob").item<float>(), 0.6f, 1e-6);
  EXPECT_NEAR(PlaneConfidence(p, depth, planes, "two_plane").item<float>(), 0.9f, 1e-6);
}


TEST(NLSPN, PlainGuidanceReadsDepthInMetres) {
  // With plain guidance the affinities depend on the depth's scale; with normalized guidance they do not
  // (depth and sparse depth are divided by the frame's mean).
  torch::manual_seed(11);
  for (const std::string guidance : {"normalized", "plain"}) {
    NLSPNOptions o;
    o.guidance = guidance;
    NLSPN spn(o);
    {
      torch::NoGradGuard no_grad;
      for (auto& p : spn->parameters()) p.copy_(torch::randn_like(p) * 0.3);
    }
    const torch::Tensor depth = torch::rand({1, 1, 12, 16}) * 3 + 1;
    const torch::Tensor sparse = torch::where(torch::rand({1, 1, 12, 16}) < 0.1, depth, torch::zeros_like(depth));
    const torch::Tensor conf = torch::rand({1, 1, 12, 16}), rgb = torch::rand({1, 3, 12, 16});
    spn->forward(depth, conf, rgb, sparse);
    const torch::Tensor a1 = spn->last_affinity().clone();
    spn->forward(depth * 2, conf, rgb, sparse * 2);
    const double change = (spn->last_affinity() - a1).abs().max().item<double>();
    if (guidance == "plain") {
      EXPECT_GT(change, 1e-3);
    } else {
      EXPECT_LT(change, 1e-5);
    }
  }
}

}  // namespace
}  // namespace rayfusion

namespace rayfusion {
namespace {

TEST(ClampToLocalSupport, KeepsEachPixelWithinTheCoarseDepthAndSamplesAroundIt) {
  // D_t is 2 m on the left half, 4 m on the right; one sample says 1 m at (2, 2).
  torch::Tensor coarse = torch::full({1, 1, 8, 12}, 2.0);
  coarse.index_put_({0, 0, torch::indexing::Slice(), torch::indexing::Slice(6, 12)}, 4.0);
  torch::Tensor sparse = torch::zeros({1, 1, 8, 12});
  sparse[0][0][2][2] = 1.0;
  torch::Tensor refined = coarse.clone().requires_grad_(true);
  torch::Tensor wild = refined * 1.0;
  wild.index_put_({0, 0, 5, 1}, 0.001);  // collapsed far from any support
  wild.index_put_({0, 0, 3, 2}, 1.2);    // below D_t but supported by the sample next to it
  wild.index_put_({0, 0, 4, 6}, 3.0);    // at the edge, between both sides
  wild.index_put_({0, 0, 0, 11}, 9.0);   // above everything around it
  const torch::Tensor out = ClampToLocalSupport(wild, coarse, sparse, 3);
  EXPECT_FLOAT_EQ(out[0][0][5][1].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(out[0][0][3][2].item<float>(), 1.2f);
  EXPECT_FLOAT_EQ(out[0][0][4][6].item<float>(), 3.0f);
  EXPECT_FLOAT_EQ(out[0][0][0][11].item<float>(), 4.0f);
  EXPECT_TRUE(torch::equal(out.index({0, 0, 7}), wild.index({0, 0, 7}))) << "unclamped pixels change";
  // The gradient passes where nothing is clamped and stops where the bound holds.
  out.sum().backward();
  EXPECT_FLOAT_EQ(refined.grad()[0][0][7][3].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(refined.grad()[0][0][0][11].item<float>(), 0.0f);
  EXPECT_THROW(ClampToLocalSupport(wild, coarse, sparse, 4), Error);
}

// Against the definition, pixel by pixel: each output lies within [min, max] of D_t and the samples in its
// window (clipped at the borders), for a batch of two and the default 17 px window.
TEST(ClampToLocalSupport, BoundsAreTheWindowExtremaOfTheCoarseDepthAndSamples) {
  torch::manual_seed(10);
  const int64_t B = 2, H = 23, W = 29, window = 17, r = window / 2;
  const torch::Tensor coarse = torch::rand({B, 1, H, W}) * 4 + 1;
  const torch::Tensor sparse = torch::where(torch::rand({B, 1, H, W}) < 0.03, torch::rand({B, 1, H, W}) * 8 + 0.5,
                                            torch::zeros({B, 1, H, W}));
  const torch::Tensor wild = torch::rand({B, 1, H, W}) * 12 - 1;
  for (bool kernel : {true, false}) {  // kernels/nlspn.h's bounds kernel, then the torch ops' pooling
  kernels::CpuTrainingKernelsGuard path(kernel);
  const torch::Tensor out = ClampToLocalSupport(wild, coarse, sparse, window);
  const auto c = coarse.accessor<float, 4>(), s = sparse.accessor<float, 4>(), x = wild.accessor<float, 4>();
  const auto o = out.accessor<float, 4>();
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t y = 0; y < H; ++y) {
      for (int64_t u = 0; u < W; ++u) {
        float lo = std::numeric_limits<float>::infinity(), hi = -lo;
        for (int64_t yy = std::max<int64_t>(0, y - r); yy <= std::min(H - 1, y + r); ++yy) {
          for (int64_t uu = std::max<int64_t>(0, u - r); uu <= std::min(W - 1, u + r); ++uu) {
            lo = std::min(lo, c[b][0][yy][uu]);
            hi = std::max(hi, c[b][0][yy][uu]);
            if (s[b][0][yy][uu] > 0) {
              lo = std::min(lo, s[b][0][yy][uu]);
              hi = std::max(hi, s[b][0][yy][uu]);
            }
          }
        }
        ASSERT_FLOAT_EQ(o[b][0][y][u], std::min(hi, std::max(lo, x[b][0][y][u])))
            << kernel << " " << b << " " << y << " " << u;
      }
    }
  }
  }
}

// The kernel's bounds as the pooling's, also where a window holds a NaN (it spreads over the window, as
// max_pool2d's) and for a window wider than the image; the same without gradients (inference).
TEST(ClampToLocalSupport, KernelBoundsMatchThePoolingIncludingNaN) {
  torch::manual_seed(12);
  const torch::Tensor coarse = torch::rand({1, 1, 9, 14}) * 3 + 1;
  coarse[0][0][4][6] = std::numeric_limits<float>::quiet_NaN();
  const torch::Tensor sparse =
      torch::where(torch::rand({1, 1, 9, 14}) < 0.2, torch::rand({1, 1, 9, 14}) * 6, torch::zeros({1, 1, 9, 14}));
  const torch::Tensor wild = torch::rand({1, 1, 9, 14}) * 10 - 2;
  for (int64_t window : {1, 3, 5, 21}) {
    torch::Tensor reference;
    {
      kernels::CpuTrainingKernelsGuard torch_ops(false);
      reference = ClampToLocalSupport(wild, coarse, sparse, window);
    }
    const torch::Tensor kernel = ClampToLocalSupport(wild, coarse, sparse, window);
    torch::Tensor inference;
    {
      torch::NoGradGuard no_grad;
      inference = ClampToLocalSupport(wild, coarse, sparse, window);
    }
    ASSERT_GT(reference.isnan().sum().item<int64_t>(), 0) << window;
    EXPECT_TRUE(torch::equal(kernel.isnan(), reference.isnan())) << window;
    EXPECT_TRUE(torch::equal(torch::nan_to_num(kernel), torch::nan_to_num(reference))) << window;
    EXPECT_TRUE(torch::equal(torch::nan_to_num(inference), torch::nan_to_num(reference))) << window;
  }
}

TEST(NLSPN, SupportWindowBoundsTheRefinedDepthOfAnyAffinities) {
  torch::manual_seed(9);
  NLSPNOptions o;
  NLSPN free_spn(o);
  o.support_window_px = 5;
  NLSPN bounded(o);
  {
    // Random large weights: affinities of both signs, propagation that extrapolates.
    torch::NoGradGuard no_grad;
    auto dst = bounded->named_parameters();
    for (auto& p : free_spn->named_parameters()) {
      p.value().copy_(torch::randn_like(p.value()) * 0.5);
      dst[p.key()].copy_(p.value());
    }
  }
  const torch::Tensor depth = torch::rand({1, 1, 20, 24}) * 3 + 1;
  const torch::Tensor sparse = torch::where(torch::rand({1, 1, 20, 24}) < 0.05, torch::rand({1, 1, 20, 24}) * 3 + 1,
                                            torch::zeros({1, 1, 20, 24}));
  const torch::Tensor conf = torch::rand({1, 1, 20, 24}), rgb = torch::rand({1, 3, 20, 24});
  torch::NoGradGuard no_grad;
  const torch::Tensor unbounded = free_spn->forward(depth, conf, rgb, sparse);
  const torch::Tensor out = bounded->forward(depth, conf, rgb, sparse);
  EXPECT_TRUE(torch::allclose(out, ClampToLocalSupport(unbounded, depth, sparse, 5)));
  EXPECT_GE(out.min().item<double>(), 1.0 - 1e-5);  // never below the smallest D_t or sample
  EXPECT_LE(out.max().item<double>(), 4.0 + 1e-5);
}

}  // namespace
}  // namespace rayfusion

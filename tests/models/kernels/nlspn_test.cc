#include "models/kernels/nlspn.h"

#include <gtest/gtest.h>

#include <limits>

#include "core/error.h"
#include "models/nlspn.h"
#include "support/kernel_paths_test_util.h"
#include "support/nlspn_test_util.h"

namespace rayfusion {
namespace kernels {
namespace {

using test::AllPaths;
using test::Near;

// W = 37: the vector loops' 16-pixel blocks and a 5-pixel tail.
constexpr int64_t kB = 2, kH = 13, kW = 37;

// TGASS on the three paths, forward and the gradients of guidance, confidence and gamma, for gamma random
// (0.3), small (0.02: sum |a| > 1 at every pixel, the normalised branch) and large (20: the weights stay
// tanh / (8 gamma) times the confidence); offsets of a few pixels, so that some taps leave the image.
TEST(NlspnKernels, AffinitiesAgreeOnAllPaths) {
  torch::manual_seed(21);
  for (double gamma : {0.3, 0.02, 20.0}) {
    const torch::Tensor guidance = (torch::randn({kB, 24, kH, kW}) * 1.5).contiguous(at::MemoryFormat::ChannelsLast);
    const torch::Tensor confidence = torch::rand({kB, 1, kH, kW}), g = torch::full({1}, gamma);
    const torch::Tensor up_w = torch::randn({kB, 9, kH, kW}), up_x = torch::randn({kB, 8, kH, kW}),
                        up_y = torch::randn({kB, 8, kH, kW});
    // One output of all three maps: weights, then pos_x, pos_y along the channels.
    auto affinities = [&](const std::vector<torch::Tensor>& in) {
      const NlspnAffinityMaps a = NlspnAffinities(in[0], in[1], in[2]);
      return torch::cat({a.weights, a.pos_x, a.pos_y}, 1);
    };
    const torch::Tensor upstream = torch::cat({up_w, up_x, up_y}, 1);
    std::vector<test::OutAndGrads> runs;
    for (KernelPath path : AllPaths()) runs.push_back(test::RunWithGrads(path, affinities, {guidance, confidence, g}, upstream));
    // gamma's gradient sums the whole image's terms (in the normalised branch to a true 0): its rounding
    // grows with the pixels.
    test::ExpectPathsAgree(runs, 1e-5, 1e-4, "gamma " + std::to_string(gamma), {1e-4, 1e-4, 2e-3});
    EXPECT_GT(runs[2].grads[1].abs().max().item<double>(), 1e-3);
    for (KernelPath path : AllPaths()) {
      const torch::Tensor out = test::RunNoGrad(path, [&] { return affinities({guidance, confidence, g}); });
      EXPECT_TRUE(Near(out, runs[2].out, 1e-5)) << KernelPathName(path) << " gamma " << gamma;
    }
  }
}

// The propagation on the three paths, forward and the gradients of depth, affinity, centre and positions,
// with and without the sparse reset, over 1 and 5 steps; positions partly past the border (clamped: no
// position gradient there).
TEST(NlspnKernels, PropagationAgreesOnAllPaths) {
  torch::manual_seed(22);
  const torch::Tensor depth = torch::rand({kB, 1, kH, kW}) * 5 + 0.5;
  const torch::Tensor affinity = torch::randn({kB, 8, kH, kW}) * 0.1, centre = 1 - affinity.sum(1, true);
  const torch::Tensor ys = torch::arange(kH, torch::kFloat32).view({1, 1, kH, 1});
  const torch::Tensor xs = torch::arange(kW, torch::kFloat32).view({1, 1, 1, kW});
  const torch::Tensor pos_x = xs + torch::randn({kB, 8, kH, kW}) * 1.5, pos_y = ys + torch::randn({kB, 8, kH, kW}) * 1.5;
  const torch::Tensor sparse = torch::where(torch::rand({kB, 1, kH, kW}) < 0.1, torch::rand({kB, 1, kH, kW}) * 5 + 0.5,
                                            torch::zeros({kB, 1, kH, kW}));
  const torch::Tensor up = torch::randn({kB, 1, kH, kW});
  for (int64_t iterations : {1, 5}) {
    for (const torch::Tensor& s : {torch::Tensor(), sparse}) {
      auto propagate = [&](const std::vector<torch::Tensor>& in) {
        return NlspnPropagate(in[0], in[1], in[2], in[3], in[4], s, iterations);
      };
      std::vector<test::OutAndGrads> runs;
      for (KernelPath path : AllPaths())
        runs.push_back(test::RunWithGrads(path, propagate, {depth, affinity, centre, pos_x, pos_y}, up));
      const std::string what = std::to_string(iterations) + " steps" + (s.defined() ? ", reset" : "");
      test::ExpectPathsAgree(runs, 1e-5, 1e-4, what);
      EXPECT_GT(runs[2].grads[3].abs().max().item<double>(), 1e-3) << what;
      for (KernelPath path : AllPaths()) {
        const torch::Tensor out = test::RunNoGrad(path, [&] { return propagate({depth, affinity, centre, pos_x, pos_y}); });
        EXPECT_TRUE(Near(out, runs[2].out, 1e-5)) << KernelPathName(path) << " " << what;
      }
    }
  }
}

// The support window's bounds on the three paths: the same values, also where a window holds a NaN (it
// spreads over the window, as max_pool2d's) and for a window wider than the image.
TEST(NlspnKernels, SupportBoundsAgreeOnAllPaths) {
  torch::manual_seed(23);
  torch::Tensor coarse = torch::rand({kB, 1, kH, kW}) * 3 + 1;
  coarse[0][0][4][6] = std::numeric_limits<float>::quiet_NaN();
  const torch::Tensor sparse = torch::where(torch::rand({kB, 1, kH, kW}) < 0.2, torch::rand({kB, 1, kH, kW}) * 6,
                                            torch::zeros({kB, 1, kH, kW}));
  for (int64_t window : {1, 5, 17, 41}) {
    std::vector<SupportBounds> bounds;
    for (KernelPath path : AllPaths()) {
      testing::ForceKernelPath force(path);
      bounds.push_back(LocalSupportBounds(coarse, sparse, window));
    }
    for (size_t p = 0; p < 2; ++p) {
      EXPECT_TRUE(Near(bounds[p].lower_m, bounds[2].lower_m, 0.0)) << window << " " << p;
      EXPECT_TRUE(Near(bounds[p].upper_m, bounds[2].upper_m, 0.0)) << window << " " << p;
    }
    EXPECT_GT(bounds[0].upper_m.isnan().sum().item<int64_t>(), 0) << window;
  }
  EXPECT_THROW(LocalSupportBounds(coarse, sparse, 4), Error);
}

// The module on the scalar path against the torch ops (the vector path against them: nlspn_test.cc), at
// inference and in training (output, input and parameter gradients).
TEST(NlspnKernels, ModuleOnTheScalarPathMatchesTheTorchOps) {
  torch::manual_seed(24);
  NLSPNOptions o;
  o.iterations = 3;
  o.support_window_px = 5;
  NLSPN spn(o);
  {
    torch::NoGradGuard no_grad;
    for (auto& p : spn->parameters()) p.copy_(torch::randn_like(p) * 0.1);
  }
  const torch::Tensor depth = torch::rand({kB, 1, kH, kW}) * 5 + 0.5, rgb = torch::rand({kB, 3, kH, kW});
  const torch::Tensor sparse = torch::where(torch::rand({kB, 1, kH, kW}) < 0.1, torch::rand({kB, 1, kH, kW}) * 5 + 0.5,
                                            torch::zeros({kB, 1, kH, kW}));
  const torch::Tensor conf = torch::rand({kB, 1, kH, kW}), up = torch::randn({kB, 1, kH, kW});
  auto run = [&](KernelPath path) {
    testing::ForceKernelPath force(path);
    return rayfusion::testing::NlspnOutputAndGrads(spn, depth, conf, rgb, sparse, up);
  };
  const auto reference = run(KernelPath::kTorchOps), scalar = run(KernelPath::kScalar);
  for (size_t i = 0; i < reference.size(); ++i) EXPECT_TRUE(Near(scalar[i], reference[i], 2e-4)) << i;
  const torch::Tensor inference = test::RunNoGrad(KernelPath::kScalar, [&] { return spn->forward(depth, conf, rgb, sparse); });
  EXPECT_TRUE(Near(inference, reference[0], 1e-5));
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion

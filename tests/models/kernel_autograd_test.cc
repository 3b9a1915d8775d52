#include "models/kernel_autograd.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "geometry/depth_planes.h"
#include "models/batch_norm.h"
#include "models/cpu_kernels.h"
#include "models/volume_layout.h"

namespace rayfusion {
namespace {

using torch::indexing::Slice;

double MaxDiff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

// The decoder's upsample-and-concatenate: forward and both gradients as the torch ops (UpsampleNearestVolume
// + CatChannels), for the kernel's shape classes: every axis doubled, an axis kept, a ratio that is
// neither (ATen's float nearest index), and contiguous or channels-last inputs.
TEST(CatUpsampledNearestWithGrad, ForwardAndGradientsMatchTheTorchOps) {
  torch::manual_seed(7);
  struct Case {
    std::vector<int64_t> skip, coarse;
  };
  const std::vector<Case> cases = {{{2, 3, 8, 6, 10}, {2, 5, 4, 3, 5}},
                                   {{1, 4, 16, 6, 8}, {1, 3, 16, 3, 4}},
                                   {{1, 2, 7, 5, 9}, {1, 3, 3, 2, 4}}};
  for (const Case& c : cases) {
    const torch::Tensor skip0 = torch::randn(c.skip), coarse0 = torch::randn(c.coarse);
    std::vector<int64_t> out_sizes = c.skip;
    out_sizes[1] += c.coarse[1];
    const torch::Tensor upstream = torch::randn(out_sizes);
    auto run = [&](bool kernels, bool channels_last) {
      CpuTrainingKernelsGuard guard(kernels);
      const auto layout = channels_last ? at::MemoryFormat::ChannelsLast3d : at::MemoryFormat::Contiguous;
      const torch::Tensor skip = skip0.contiguous(layout).clone().requires_grad_();
      const torch::Tensor coarse = coarse0.contiguous(layout).clone().requires_grad_();
      const torch::Tensor out = CatSkipAndUpsampled(skip, coarse);
      (out * upstream).sum().backward();
      return std::vector<torch::Tensor>{out.detach(), skip.grad(), coarse.grad()};
    };
    const auto expected = run(false, false);
    EXPECT_GT(expected[2].abs().max().item<double>(), 0.1);
    for (bool channels_last : {false, true}) {
      const auto got = run(true, channels_last);
      SCOPED_TRACE(::testing::Message() << "skip " << c10::IntArrayRef(c.skip) << " coarse " << c10::IntArrayRef(c.coarse) << " channels_last "
                                        << channels_last);
      ASSERT_EQ(got[0].sizes(), expected[0].sizes());
      EXPECT_LT(MaxDiff(got[0], expected[0]), 1e-6);
      EXPECT_LT(MaxDiff(got[1], expected[1]), 1e-6);
      EXPECT_LT(MaxDiff(got[2], expected[2]), 1e-5);
    }
  }
  EXPECT_THROW(CatUpsampledNearestBackwardCpu(torch::randn({1, 4, 2, 2, 2}), 2, {1, 3, 1, 1, 1}), Error);
}

}  // namespace
}  // namespace rayfusion

namespace rayfusion {
namespace {

// The training BatchNorm + activation kernel against torch's batch_norm and the in-place activation:
// output, running statistics, num_batches_tracked and the gradients of input, weight and bias, for odd and
// vector-wide channel counts, batches of one and more, and a non-channels-last input (the fallback).
TEST(BatchNormActivationWithGrad, MatchesTorchBatchNormAndActivation) {
  torch::manual_seed(11);
  struct Case {
    std::vector<int64_t> sizes;
    bool channels_last;
  };
  const std::vector<Case> cases = {{{2, 5, 7, 9}, true}, {{1, 32, 16, 300}, true}, {{3, 16, 4, 4}, true},
                                   {{2, 6, 5, 5}, false}};
  for (const Case& c : cases) {
    for (NormActivation act : {NormActivation::kElu, NormActivation::kRelu}) {
      // An offset mean: the kernel's shifted sums must not cancel.
      const torch::Tensor x0 = (torch::randn(c.sizes) * 2 + 3)
                                   .contiguous(c.channels_last ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous);
      const torch::Tensor upstream = torch::randn(c.sizes);
      auto run = [&](bool kernels) {
        CpuTrainingKernelsGuard guard(kernels);
        torch::manual_seed(12);
        SyncBatchNorm2d bn(c.sizes[1]);
        {
          torch::NoGradGuard no_grad;
          bn->weight.copy_(torch::rand({c.sizes[1]}) + 0.5);
          bn->bias.copy_(torch::randn({c.sizes[1]}));
        }
        bn->train();
        const torch::Tensor x = x0.clone().requires_grad_();
        const torch::Tensor y = BatchNormActivation(x, *bn, act);
        (y * upstream).sum().backward();
        return std::vector<torch::Tensor>{y.detach(), x.grad(), bn->weight.grad(), bn->bias.grad(),
                                          bn->running_mean.clone(), bn->running_var.clone(),
                                          bn->num_batches_tracked.clone().to(torch::kFloat)};
      };
      const auto expected = run(false), got = run(true);
      SCOPED_TRACE(::testing::Message() << c10::IntArrayRef(c.sizes) << (act == NormActivation::kElu ? " elu" : " relu"));
      if (c.channels_last) {
        EXPECT_TRUE(got[0].is_contiguous(at::MemoryFormat::ChannelsLast));
      }
      const char* names[] = {"y", "grad x", "grad weight", "grad bias", "running_mean", "running_var", "batches"};
      for (size_t i = 0; i < got.size(); ++i) {
        const double scale = std::max(1.0, expected[i].abs().max().item<double>());
        EXPECT_LT(MaxDiff(got[i], expected[i]) / scale, 2e-5) << names[i];
      }
      EXPECT_GT(expected[1].abs().max().item<double>(), 1e-3);
    }
  }
  EXPECT_THROW(BatchNormActivationCpu(torch::randn({1, 3, 1, 1}), torch::ones({3}), torch::zeros({3}), 1e-5,
                                      NormActivation::kElu), Error);
}

}  // namespace
}  // namespace rayfusion

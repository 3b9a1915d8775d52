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


#include "models/kernels/volume_ops.h"

#include <gtest/gtest.h>

#include <limits>

#include "core/error.h"
#include "models/volume_layout.h"
#include "support/kernel_paths_test_util.h"

namespace rayfusion {
namespace kernels {
namespace {

using test::AllPaths;
using test::Near;
namespace F = torch::nn::functional;

struct CatCase {
  std::vector<int64_t> skip, coarse;
};

// The decoder's upsample-and-concatenate on the three paths, forward and both gradients, for the kernels'
// shape classes (every axis doubled, an axis kept, ratios that are neither: ATen's float nearest index),
// contiguous or channels-last; and without gradients, float and bf16, as F::interpolate + torch::cat.
TEST(VolumeOpsKernels, CatSkipAndUpsampledAgreesOnAllPaths) {
  torch::manual_seed(7);
  const std::vector<CatCase> cases = {{{2, 3, 8, 6, 10}, {2, 5, 4, 3, 5}},
                                      {{1, 4, 16, 6, 8}, {1, 3, 16, 3, 4}},
                                      {{1, 2, 7, 5, 9}, {1, 3, 3, 2, 4}}};
  for (const CatCase& c : cases) {
    const torch::Tensor skip0 = torch::randn(c.skip), coarse0 = torch::randn(c.coarse);
    std::vector<int64_t> out_sizes = c.skip;
    out_sizes[1] += c.coarse[1];
    const torch::Tensor upstream = torch::randn(out_sizes);
    const std::vector<int64_t> fine_dhw(c.skip.begin() + 2, c.skip.end());
    const torch::Tensor expected =
        torch::cat({skip0, F::interpolate(coarse0, F::InterpolateFuncOptions().size(fine_dhw).mode(torch::kNearest))}, 1);
    for (auto layout : {at::MemoryFormat::Contiguous, at::MemoryFormat::ChannelsLast3d}) {
      const torch::Tensor skip = skip0.contiguous(layout), coarse = coarse0.contiguous(layout);
      auto cat = [&](const std::vector<torch::Tensor>& in) { return CatSkipAndUpsampled(in[0], in[1]); };
      std::vector<test::OutAndGrads> runs;
      for (KernelPath path : AllPaths()) runs.push_back(test::RunWithGrads(path, cat, {skip, coarse}, upstream));
      const std::string what = "skip " + c10::str(c10::IntArrayRef(c.skip)) + " coarse " + c10::str(c10::IntArrayRef(c.coarse));
      test::ExpectPathsAgree(runs, 0.0, 1e-6, what);
      EXPECT_TRUE(runs[0].out.equal(expected)) << what;
      EXPECT_GT(runs[2].grads[1].abs().max().item<double>(), 0.1);
      for (KernelPath path : AllPaths()) {
        for (auto type : {torch::kFloat32, torch::kBFloat16}) {
          const torch::Tensor out = test::RunNoGrad(path, [&] { return CatSkipAndUpsampled(skip.to(type), coarse.to(type)); });
          EXPECT_EQ(out.scalar_type(), type);
          EXPECT_TRUE(out.equal(expected.to(type))) << KernelPathName(path) << " " << what;
          EXPECT_TRUE(out.is_contiguous(at::MemoryFormat::ChannelsLast3d));
        }
      }
    }
  }
  torch::NoGradGuard no_grad;
  EXPECT_THROW(CatSkipAndUpsampled(torch::randn({1, 2, 3, 4}), torch::randn({1, 2, 3, 4, 5})), Error);
}

// The 2 x 2 x 2 max pool on the three paths as max_pool3d with ceil mode (odd sizes), float and bf16; a NaN
// wins its window on every path.
TEST(VolumeOpsKernels, MaxPoolAgreesOnAllPaths) {
  torch::manual_seed(1);
  for (const auto& size : {std::vector<int64_t>{2, 3, 8, 6, 10}, std::vector<int64_t>{1, 5, 5, 7, 9}}) {
    torch::Tensor x = torch::randn(size);
    x.index_put_({0, 2, 1, 3, 4}, std::numeric_limits<float>::quiet_NaN());
    const torch::Tensor expected = F::max_pool3d(x, F::MaxPool3dFuncOptions(2).ceil_mode(true));
    for (auto type : {torch::kFloat32, torch::kBFloat16}) {
      const torch::Tensor v = ToChannelsLast3d(x.to(type));
      for (KernelPath path : AllPaths()) {
        const torch::Tensor pooled = test::RunNoGrad(path, [&] { return MaxPoolVolume2(v); });
        EXPECT_EQ(pooled.scalar_type(), type);
        EXPECT_TRUE(pooled.is_contiguous(at::MemoryFormat::ChannelsLast3d)) << KernelPathName(path);
        EXPECT_TRUE(Near(pooled, expected.to(type), 0.0)) << KernelPathName(path) << " " << c10::toString(type);
      }
    }
    // With gradients the torch ops run (the kernel has no backward).
    const torch::Tensor xg = ToChannelsLast3d(x).requires_grad_();
    const torch::Tensor pooled = MaxPoolVolume2(xg);
    EXPECT_TRUE(pooled.requires_grad());
    EXPECT_TRUE(Near(pooled.detach(), expected, 0.0));
  }
}

// ELU in place on the three paths, float within float rounding of torch::elu and bf16 (computed in float,
// rounded once) within one bf16 rounding of it; a strided tensor (not dense) takes the torch op.
TEST(VolumeOpsKernels, EluInPlaceAgreesOnAllPaths) {
  torch::manual_seed(6);
  const torch::Tensor x = torch::randn({3, 1001}) * 4;
  const torch::Tensor expected = torch::elu(x);
  for (KernelPath path : AllPaths()) {
    torch::Tensor f = x.clone(), b = x.to(torch::kBFloat16);
    test::RunNoGrad(path, [&] { return EluInPlace(f); });
    test::RunNoGrad(path, [&] { return EluInPlace(b); });
    EXPECT_TRUE(Near(f, expected, 1e-6)) << KernelPathName(path);
    const torch::Tensor expected_bf16 = torch::elu(x.to(torch::kBFloat16).to(torch::kFloat32));
    EXPECT_EQ(b.scalar_type(), torch::kBFloat16);
    EXPECT_TRUE(((b.to(torch::kFloat32) - expected_bf16).abs() <= expected_bf16.abs() * (1.0 / 128) + 1e-6).all().item<bool>())
        << KernelPathName(path);
  }
  torch::Tensor strided = x.clone().t();
  {
    torch::NoGradGuard no_grad;
    EluInPlace(strided);
  }
  EXPECT_TRUE(Near(strided.t(), expected, 1e-6));
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion

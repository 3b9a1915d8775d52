#include "models/kernels/add_layer_norm.h"

#include <gtest/gtest.h>

#include <limits>

#include "support/kernel_paths_test_util.h"

namespace rayfusion {
namespace kernels {
namespace {

using test::AllPaths;
using test::Near;

// LayerNorm of x + residual on the three paths (inference: the kernel has no backward) against
// torch::layer_norm of the sum: C = 16, 32 and 64 (the kernels), 20 (the torch ops on every path), with and
// without a residual, on a strided input.
TEST(AddLayerNormKernels, AllPathsMatchLayerNormOfTheSum) {
  torch::manual_seed(8);
  for (int64_t C : {16, 32, 64, 20}) {
    const torch::Tensor x = torch::randn({2, 5, 7, C}) * 3 + 1, r = torch::randn({2, 5, 7, C});
    const torch::Tensor w = torch::randn({C}), b = torch::randn({C});
    const torch::Tensor expected = torch::layer_norm(x + r, {C}, w, b, 1e-5);
    for (KernelPath path : AllPaths()) {
      auto norm = [&](const torch::Tensor& a, const torch::Tensor& res) {
        return test::RunNoGrad(path, [&] { return AddLayerNorm(a, res, {C}, w, b, 1e-5); });
      };
      const std::string what = std::string(KernelPathName(path)) + " C " + std::to_string(C);
      EXPECT_TRUE(Near(norm(x, r), expected, 1e-5)) << what;
      EXPECT_TRUE(Near(norm(x, torch::Tensor()), torch::layer_norm(x, {C}, w, b, 1e-5), 1e-5)) << what;
      EXPECT_TRUE(Near(norm(x.transpose(1, 2), r.transpose(1, 2)), expected.transpose(1, 2), 1e-5)) << what;
    }
  }
}

// A NaN stays in its row on every path; with gradients the torch ops run (and give one).
TEST(AddLayerNormKernels, NanStaysInItsRowAndGradientsTakeTheTorchOps) {
  torch::Tensor x = torch::randn({3, 32});
  x[1][4] = std::numeric_limits<float>::quiet_NaN();
  for (KernelPath path : AllPaths()) {
    const torch::Tensor y =
        test::RunNoGrad(path, [&] { return AddLayerNorm(x, torch::Tensor(), {32}, torch::ones({32}), torch::zeros({32}), 1e-5); });
    EXPECT_TRUE(y[1].isnan().all().item<bool>()) << KernelPathName(path);
    EXPECT_FALSE(y[0].isnan().any().item<bool>() || y[2].isnan().any().item<bool>()) << KernelPathName(path);
  }
  const torch::Tensor w = torch::ones({32}).requires_grad_();
  AddLayerNorm(torch::randn({3, 32}), torch::Tensor(), {32}, w, torch::zeros({32}), 1e-5).sum().backward();
  EXPECT_TRUE(w.grad().defined());
}

// bf16 inference: the kernels read bf16 tokens as they are and write bf16, the statistics in float: the
// float result rounded once (half a bf16 step, plus float summation order); the torch ops (bf16 throughout)
// within a few steps.
TEST(AddLayerNormKernels, Bf16OnAllPaths) {
  torch::manual_seed(12);
  const torch::Tensor x = (torch::randn({5, 7, 32}) * 3 + 1).to(torch::kBFloat16), r = torch::randn({5, 7, 32}).to(torch::kBFloat16);
  const torch::Tensor w = torch::randn({32}), b = torch::randn({32});
  for (const torch::Tensor& residual : {r, torch::Tensor()}) {
    const torch::Tensor sum = residual.defined() ? x.to(torch::kFloat32) + residual.to(torch::kFloat32) : x.to(torch::kFloat32);
    const torch::Tensor expected = torch::layer_norm(sum, {32}, w, b, 1e-5);
    for (KernelPath path : {KernelPath::kVector, KernelPath::kScalar}) {
      const torch::Tensor got = test::RunNoGrad(path, [&] { return AddLayerNorm(x, residual, {32}, w, b, 1e-5); });
      EXPECT_EQ(got.scalar_type(), torch::kBFloat16);
      EXPECT_TRUE(((got.to(torch::kFloat32) - expected).abs() <= expected.abs() * (1.0 / 256) + 1e-5).all().item<bool>())
          << KernelPathName(path);
    }
  }
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion

#include "models/cpu_kernels.h"

#include <gtest/gtest.h>

#include <limits>

#include "core/error.h"
#include "models/kernel_autograd.h"
#include "models/volume_layout.h"

namespace rayfusion {
namespace {

using torch::indexing::Slice;


// The add + LayerNorm kernel against torch::layer_norm of the sum: C = 16, 32 and 64 (the kernel), 20 (the
// torch fallback), with and without a residual, on a strided input, and a NaN kept to its row.
TEST(AddLayerNormKernel, MatchesTheTorchOps) {
  torch::manual_seed(8);
  for (int64_t C : {16, 32, 64, 20}) {
    const torch::Tensor x = torch::randn({2, 5, 7, C}) * 3 + 1, r = torch::randn({2, 5, 7, C});
    const torch::Tensor w = torch::randn({C}), b = torch::randn({C});
    const torch::Tensor expected = torch::layer_norm(x + r, {C}, w, b, 1e-5);
    EXPECT_LT((AddLayerNormCpu(x, r, w, b, 1e-5) - expected).abs().max().item<float>(), 1e-5f) << C;
    EXPECT_LT((AddLayerNormCpu(x, torch::Tensor(), w, b, 1e-5) - torch::layer_norm(x, {C}, w, b, 1e-5))
                  .abs().max().item<float>(), 1e-5f) << C;
    const torch::Tensor strided = x.transpose(1, 2);
    EXPECT_LT((AddLayerNormCpu(strided, r.transpose(1, 2), w, b, 1e-5) - expected.transpose(1, 2))
                  .abs().max().item<float>(), 1e-5f) << C;
  }
  torch::Tensor x = torch::randn({3, 32});
  x[1][4] = std::numeric_limits<float>::quiet_NaN();
  const torch::Tensor y = AddLayerNormCpu(x, torch::Tensor(), torch::ones({32}), torch::zeros({32}), 1e-5);
  EXPECT_TRUE(y[1].isnan().all().item<bool>());
  EXPECT_FALSE(y[0].isnan().any().item<bool>() || y[2].isnan().any().item<bool>());
}

// bf16 inference's fusion stage: the LayerNorm reads bf16
// volumes as they are and write bf16, computing in float. On the same (bf16) values they give the float
// kernels' results rounded once to bf16: at most half a bf16 step apart (plus float summation order).
bool WithinOneBf16Rounding(const torch::Tensor& got_bf16, const torch::Tensor& expected_float) {
  const torch::Tensor got = got_bf16.to(torch::kFloat32);
  return ((got - expected_float).abs() <= expected_float.abs() * (1.0 / 256) + 1e-5).all().item<bool>();
}

TEST(Bf16FusionKernels, LayerNormGivesTheFloatKernelsValues) {
  torch::manual_seed(12);
  torch::NoGradGuard no_grad;
  auto bf16 = [](const torch::Tensor& t) { return t.to(torch::kBFloat16); };
  auto f32 = [](const torch::Tensor& t) { return t.to(torch::kFloat32); };
  // LayerNorm of x + residual, and of x alone.
  const torch::Tensor x = bf16(torch::randn({5, 7, 32}) * 3 + 1), r = bf16(torch::randn({5, 7, 32}));
  const torch::Tensor w = torch::randn({32}), b = torch::randn({32});
  for (const torch::Tensor& residual : {r, torch::Tensor()}) {
    const torch::Tensor got = AddLayerNormCpu(x, residual, w, b, 1e-5);
    EXPECT_EQ(got.scalar_type(), torch::kBFloat16);
    EXPECT_TRUE(WithinOneBf16Rounding(got, AddLayerNormCpu(f32(x), residual.defined() ? f32(residual) : residual, w, b, 1e-5)));
  }
}

}  // namespace
}  // namespace rayfusion

#include "models/cpu_kernels.h"

#include <gtest/gtest.h>

#include <limits>

#include "core/error.h"
#include "models/kernel_autograd.h"
#include "models/volume_alignment.h"
#include "models/volume_layout.h"

namespace rayfusion {
namespace {

using torch::indexing::Slice;


TEST(VolumeSamplingKernel, MatchesGridSampleWithZeroPaddingAndMask) {
  torch::manual_seed(5);
  const int64_t B = 2, C = 5, D = 6, h = 7, w = 9;
  const torch::Tensor volume = torch::randn({B, C, D, h, w});
  // Coordinates inside, on the border and partly or fully outside the grid.
  const torch::Tensor coords = torch::stack({torch::rand({B, 4, 5, 3}) * (w + 1) - 1.0, torch::rand({B, 4, 5, 3}) * (h + 1) - 1.0,
                                             torch::rand({B, 4, 5, 3}) * (D + 1) - 1.0}, -1);
  const torch::Tensor valid = torch::rand({B, 4, 5, 3}) > 0.2;
  auto normalise = [](const torch::Tensor& c, int64_t n) { return c * (2.0 / (n - 1)) - 1.0; };
  const torch::Tensor grid = torch::stack({normalise(coords.select(-1, 0), w), normalise(coords.select(-1, 1), h),
                                           normalise(coords.select(-1, 2), D)}, -1);
  namespace F = torch::nn::functional;
  const torch::Tensor expected =
      F::grid_sample(volume, grid, F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(true)) *
      valid.unsqueeze(1);
  for (const torch::Tensor& input : {volume, ToChannelsLast3d(volume)}) {
    const torch::Tensor got = SampleVolumeTrilinearCpu(input, coords, valid);
    ASSERT_EQ(got.sizes(), expected.sizes());
    EXPECT_LT((got - expected).abs().max().item<float>(), 1e-5);
    EXPECT_TRUE(got.is_contiguous(at::MemoryFormat::ChannelsLast3d));
  }
  EXPECT_THROW(SampleVolumeTrilinearCpu(volume, coords.narrow(4, 0, 2), valid), Error);
}

TEST(VolumeSamplingKernel, AlignmentGivesTheSameVolumeOnBothPaths) {
  torch::manual_seed(6);
  const DepthPlanes planes(0.5, 8.0, 16);
  const torch::Tensor previous = torch::randn({1, 4, 16, 10, 12});
  const torch::Tensor K = torch::tensor({{11.0, 0.0, 5.5}, {0.0, 11.0, 4.5}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  torch::Tensor moved = torch::eye(4).unsqueeze(0);
  moved.index_put_({0, 0, 3}, 0.3);
  moved.index_put_({0, 2, 3}, -0.2);
  moved.index_put_({0, 0, 1}, 0.05);  // a small rotation-like shear is fine for the comparison
  moved.index_put_({0, 1, 0}, -0.05);
  const AlignedVolume reference = AlignVolume(previous, torch::eye(4).unsqueeze(0), moved, K, planes);
  AlignedVolume fast;
  {
    torch::InferenceMode guard;
    fast = AlignVolume(previous, torch::eye(4).unsqueeze(0), moved, K, planes);
  }
  EXPECT_TRUE(fast.mask.equal(reference.mask));
  EXPECT_GT(reference.mask.sum().item<float>(), 100.0f);
  EXPECT_LT((fast.volume - reference.volume).abs().max().item<float>(), 1e-4);
}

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

// The volume kernels on bf16 (bf16 inference's U-Net): max pool and upsample-concatenate move the same
// values as on float, and ELU is torch's bf16 ELU within one bf16 rounding step.
TEST(VolumeKernels, Bf16VolumesGiveTheFloatKernelsValues) {
  torch::manual_seed(6);
  torch::NoGradGuard no_grad;
  torch::Tensor v = torch::randn({1, 5, 5, 7, 6}).to(torch::kBFloat16).contiguous(at::MemoryFormat::ChannelsLast3d);
  v.index_put_({0, 2, 1, 3, 4}, std::numeric_limits<float>::quiet_NaN());
  const torch::Tensor pooled = MaxPoolVolume2Cpu(v), pooled_float = MaxPoolVolume2Cpu(v.to(torch::kFloat32));
  EXPECT_EQ(pooled.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(pooled.is_contiguous(at::MemoryFormat::ChannelsLast3d));
  EXPECT_TRUE(torch::isnan(pooled[0][2][0][1][2]).item<bool>());  // NaN propagates
  EXPECT_TRUE(torch::nan_to_num(pooled.to(torch::kFloat32), 7.0).equal(torch::nan_to_num(pooled_float, 7.0)));
  const torch::Tensor coarse = torch::randn({1, 3, 3, 4, 3}).to(torch::kBFloat16);
  const torch::Tensor skip = torch::nan_to_num(v, 0.0);
  const torch::Tensor cat = CatUpsampledNearestCpu(skip, coarse);
  EXPECT_EQ(cat.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(cat.to(torch::kFloat32).equal(CatUpsampledNearestCpu(skip.to(torch::kFloat32), coarse.to(torch::kFloat32))));
  EXPECT_THROW(CatUpsampledNearestCpu(skip, coarse.to(torch::kFloat32)), Error);  // types differ
  torch::Tensor x = (torch::randn({3, 1000}) * 4).to(torch::kBFloat16);
  const torch::Tensor expected = torch::elu(x.to(torch::kFloat32)).to(torch::kBFloat16).to(torch::kFloat32);
  EluInPlaceCpu(x);
  EXPECT_EQ(x.scalar_type(), torch::kBFloat16);
  const torch::Tensor got = x.to(torch::kFloat32);
  EXPECT_TRUE(((got - expected).abs() <= expected.abs() * (1.0 / 128) + 1e-6).all().item<bool>());
}

// bf16 inference's fusion stage: the LayerNorm and the alignment's sampling read bf16
// volumes as they are and write bf16, computing in float. On the same (bf16) values they give the float
// kernels' results rounded once to bf16: at most half a bf16 step apart (plus float summation order).
bool WithinOneBf16Rounding(const torch::Tensor& got_bf16, const torch::Tensor& expected_float) {
  const torch::Tensor got = got_bf16.to(torch::kFloat32);
  return ((got - expected_float).abs() <= expected_float.abs() * (1.0 / 256) + 1e-5).all().item<bool>();
}

TEST(Bf16FusionKernels, LayerNormAndSamplingGiveTheFloatKernelsValues) {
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
  // Trilinear sampling, coordinates partly outside the grid and some voxels invalid.
  const torch::Tensor volume = bf16(torch::randn({1, 32, 6, 7, 9})).contiguous(at::MemoryFormat::ChannelsLast3d);
  const torch::Tensor coords = torch::stack({torch::rand({1, 4, 5, 3}) * 10 - 1.0, torch::rand({1, 4, 5, 3}) * 8 - 1.0,
                                             torch::rand({1, 4, 5, 3}) * 7 - 1.0}, -1);
  const torch::Tensor valid = torch::rand({1, 4, 5, 3}) > 0.2;
  const torch::Tensor sampled = SampleVolumeTrilinearCpu(volume, coords, valid);
  EXPECT_EQ(sampled.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(sampled.is_contiguous(at::MemoryFormat::ChannelsLast3d));
  EXPECT_TRUE(WithinOneBf16Rounding(sampled, SampleVolumeTrilinearCpu(f32(volume), coords, valid)));
  EXPECT_TRUE((sampled.to(torch::kFloat32) * torch::logical_not(valid).unsqueeze(1)).eq(0).all().item<bool>());
}

}  // namespace
}  // namespace rayfusion

#include "models/kernels/trilinear_sampling.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "geometry/depth_planes.h"
#include "models/volume_alignment.h"
#include "models/volume_layout.h"
#include "support/kernel_paths_test_util.h"

namespace rayfusion {
namespace kernels {
namespace {

using test::AllPaths;
using test::Near;
namespace F = torch::nn::functional;

struct Coordinates {
  torch::Tensor x, y, z, valid;
};

// Coordinates inside, on the border and partly or fully outside a D x h x w grid; some voxels invalid.
Coordinates RandomCoordinates(int64_t B, int64_t D, int64_t h, int64_t w) {
  return {torch::rand({B, 4, 5, 3}) * (w + 1) - 1.0, torch::rand({B, 4, 5, 3}) * (h + 1) - 1.0,
          torch::rand({B, 4, 5, 3}) * (D + 1) - 1.0, torch::rand({B, 4, 5, 3}) > 0.2};
}

// The test's own reference: grid_sample with zeros padding and align_corners, times the valid mask.
torch::Tensor GridSampleReference(const torch::Tensor& volume, const Coordinates& c) {
  const int64_t D = volume.size(2), h = volume.size(3), w = volume.size(4);
  auto normalise = [](const torch::Tensor& t, int64_t n) { return t * (2.0 / (n - 1)) - 1.0; };
  const torch::Tensor grid = torch::stack({normalise(c.x, w), normalise(c.y, h), normalise(c.z, D)}, -1);
  return F::grid_sample(volume, grid,
                        F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(true)) *
         c.valid.unsqueeze(1);
}

// Forward and the volume's gradient on the three paths, for a contiguous and a channels-last volume, with
// 5 channels and with 32 (the width the vector loop runs over).
TEST(TrilinearSamplingKernels, AllPathsAgreeForwardAndBackward) {
  torch::manual_seed(5);
  for (const int64_t C : {5, 32}) {
    const int64_t B = 2, D = 6, h = 7, w = 9;
    const Coordinates c = RandomCoordinates(B, D, h, w);
    const torch::Tensor volume0 = torch::randn({B, C, D, h, w}), up = torch::randn({B, C, 4, 5, 3});
    const torch::Tensor expected = GridSampleReference(volume0, c);
    for (const torch::Tensor& volume : {volume0, volume0.contiguous(at::MemoryFormat::ChannelsLast3d)}) {
      auto sample = [&](const std::vector<torch::Tensor>& in) { return SampleVolumeTrilinear(in[0], c.x, c.y, c.z, c.valid); };
      std::vector<test::OutAndGrads> runs;
      for (KernelPath path : AllPaths()) runs.push_back(test::RunWithGrads(path, sample, {volume}, up));
      test::ExpectPathsAgree(runs, 1e-5, 1e-5, "C " + std::to_string(C));
      EXPECT_TRUE(Near(runs[0].out, expected, 1e-5));
      EXPECT_TRUE(runs[0].out.is_contiguous(at::MemoryFormat::ChannelsLast3d));
      EXPECT_GT(runs[0].grads[0].abs().max().item<double>(), 0.1);
      for (KernelPath path : AllPaths()) {
        const torch::Tensor out = test::RunNoGrad(path, [&] { return SampleVolumeTrilinear(volume, c.x, c.y, c.z, c.valid); });
        EXPECT_TRUE(Near(out, expected, 1e-5)) << KernelPathName(path);
      }
    }
  }
}

// bf16 inference: the kernels read a bf16 volume as it is and write bf16, summing in float: the float
// result rounded once (half a bf16 step, plus float summation order); exact zeros where invalid. (No torch
// ops here: LibTorch 1.13's grid_sample has no bf16 CPU kernel.)
TEST(TrilinearSamplingKernels, Bf16VolumeOnBothKernelPaths) {
  torch::manual_seed(12);
  const torch::Tensor volume =
      torch::randn({1, 32, 6, 7, 9}).to(torch::kBFloat16).contiguous(at::MemoryFormat::ChannelsLast3d);
  const Coordinates c = RandomCoordinates(1, 6, 7, 9);
  const torch::Tensor expected = GridSampleReference(volume.to(torch::kFloat32), c);
  for (KernelPath path : {KernelPath::kVector, KernelPath::kScalar}) {
    const torch::Tensor got = test::RunNoGrad(path, [&] { return SampleVolumeTrilinear(volume, c.x, c.y, c.z, c.valid); });
    ASSERT_EQ(got.scalar_type(), torch::kBFloat16) << KernelPathName(path);
    EXPECT_TRUE(((got.to(torch::kFloat32) - expected).abs() <= expected.abs() * (1.0 / 256) + 1e-5).all().item<bool>())
        << KernelPathName(path);
    EXPECT_TRUE((got.to(torch::kFloat32) * torch::logical_not(c.valid).unsqueeze(1)).eq(0).all().item<bool>());
  }
}

// Through the whole alignment: the aligned volume and the previous volume's gradient are the same on every
// path, with and without gradients.
TEST(TrilinearSamplingKernels, AlignmentIsTheSameOnEveryPath) {
  torch::manual_seed(6);
  const DepthPlanes planes(0.5, 8.0, 16);
  const torch::Tensor previous0 = torch::randn({1, 4, 16, 10, 12});
  const torch::Tensor K = torch::tensor({{11.0, 0.0, 5.5}, {0.0, 11.0, 4.5}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  torch::Tensor moved = torch::eye(4).unsqueeze(0);
  moved.index_put_({0, 0, 3}, 0.3);
  moved.index_put_({0, 2, 3}, -0.2);
  moved.index_put_({0, 0, 1}, 0.05);  // a small rotation-like shear is fine for the comparison
  moved.index_put_({0, 1, 0}, -0.05);
  const torch::Tensor upstream = torch::randn({1, 4, 16, 10, 12});
  auto align = [&](const std::vector<torch::Tensor>& in) {
    return AlignVolume(in[0], torch::eye(4).unsqueeze(0), moved, K, planes).volume;
  };
  std::vector<test::OutAndGrads> runs;
  for (KernelPath path : AllPaths()) runs.push_back(test::RunWithGrads(path, align, {previous0}, upstream));
  test::ExpectPathsAgree(runs, 1e-5, 1e-5, "alignment");
  EXPECT_GT(runs[2].grads[0].abs().max().item<double>(), 0.1);
  const AlignedVolume reference = AlignVolume(previous0, torch::eye(4).unsqueeze(0), moved, K, planes);
  EXPECT_GT(reference.mask.sum().item<float>(), 100.0f);
  for (KernelPath path : AllPaths()) {
    testing::ForceKernelPath force(path);
    torch::InferenceMode guard;
    const AlignedVolume fast = AlignVolume(previous0, torch::eye(4).unsqueeze(0), moved, K, planes);
    EXPECT_TRUE(fast.mask.equal(reference.mask));
    EXPECT_TRUE(Near(fast.volume, reference.volume, 1e-5)) << KernelPathName(path);
  }
}

// Coordinates that need a gradient take the torch ops (the kernels give the volume's only); bad shapes are
// refused.
TEST(TrilinearSamplingKernels, DispatchAndBadShapes) {
  torch::manual_seed(7);
  const torch::Tensor volume = torch::randn({1, 3, 4, 5, 6}).requires_grad_();
  Coordinates c = RandomCoordinates(1, 4, 5, 6);
  c.x = c.x.clone().requires_grad_();
  const torch::Tensor out = SampleVolumeTrilinear(volume, c.x, c.y, c.z, c.valid);
  out.sum().backward();
  EXPECT_TRUE(c.x.grad().defined());
  EXPECT_TRUE(Near(out.detach(), GridSampleReference(volume.detach(), c), 1e-5));
  EXPECT_THROW(SampleVolumeTrilinear(volume, c.x, c.y.narrow(3, 0, 2), c.z, c.valid), Error);
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion

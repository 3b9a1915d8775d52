#include "models/kernels/sparse_volume.h"

#include <gtest/gtest.h>

#include <limits>

#include "support/kernel_paths_test_util.h"

namespace rayfusion {
namespace kernels {
namespace {

using test::AllPaths;
using test::Near;

// The sparse volume on the three paths, without and with gradients on (the kernel serves both), for two
// batches, samples below d_min and beyond d_max, and negative entries (no sample). (A NaN sample is left
// out: the kernels skip it, the torch ops turn it into NaN residuals on every plane, 0 * NaN.)
TEST(SparseVolumeKernels, AllPathsAgree) {
  const DepthPlanes planes(0.5, 8.0, 16);
  torch::Tensor sparse = test::SparseDepthAroundThePlanes();
  std::vector<torch::Tensor> runs;
  for (KernelPath path : AllPaths()) {
    for (bool grad : {false, true}) {
      testing::ForceKernelPath force(path);
      torch::AutoGradMode mode(grad);
      runs.push_back(SparseVolumeUnshuffle(sparse, planes));
    }
  }
  const torch::Tensor& reference = runs[4];
  EXPECT_EQ(reference.narrow(1, 0, 16).sum().item<float>(), static_cast<float>((sparse > 0).sum().item<int64_t>()));
  EXPECT_FLOAT_EQ(reference[1][16 + 15][15][5][4].item<float>(), 0.5f);
  for (size_t i = 0; i < runs.size(); ++i) {
    EXPECT_TRUE(torch::equal(runs[i].narrow(1, 0, 16), reference.narrow(1, 0, 16))) << i;
    EXPECT_TRUE(Near(runs[i], reference, 1e-6)) << i;
  }
  for (size_t i = 0; i < 4; ++i) EXPECT_TRUE(runs[i].is_contiguous(at::MemoryFormat::ChannelsLast3d)) << i;
  // A NaN sample: no sample for the kernels, on both kernel paths.
  sparse[1][0][4][4] = std::numeric_limits<float>::quiet_NaN();
  for (KernelPath path : {KernelPath::kVector, KernelPath::kScalar}) {
    const torch::Tensor got = test::RunNoGrad(path, [&] { return SparseVolumeUnshuffle(sparse, planes); });
    EXPECT_TRUE(torch::equal(got, runs[0])) << KernelPathName(path);
  }
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion

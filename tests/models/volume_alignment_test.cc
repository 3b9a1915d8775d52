#include "models/volume_alignment.h"

#include <gtest/gtest.h>

#include "geometry/intrinsics.h"

namespace rayfusion {
namespace {

torch::Tensor Translation(double x, double y, double z) {
  torch::Tensor T = torch::eye(4).unsqueeze(0);
  T[0][0][3] = x;
  T[0][1][3] = y;
  T[0][2][3] = z;
  return T;
}

TEST(QuarterIntrinsics, MatchesIntrinsicsScaled) {
  Intrinsics K{500.0, 480.0, 319.5, 239.5};
  const Intrinsics q = K.Scaled(0.25, 0.25);
  const torch::Tensor Kq = QuarterIntrinsics(K.ToTensor().unsqueeze(0));
  EXPECT_NEAR(Kq[0][0][0].item<double>(), q.fx_px, 1e-4);
  EXPECT_NEAR(Kq[0][1][1].item<double>(), q.fy_px, 1e-4);
  EXPECT_NEAR(Kq[0][0][2].item<double>(), q.cx_px, 1e-4);
  EXPECT_NEAR(Kq[0][1][2].item<double>(), q.cy_px, 1e-4);
}

TEST(VolumeAlignment, IdentityPoseReproducesTheVolume) {
  const DepthPlanes planes(0.5, 8.0, 16);
  const torch::Tensor volume = torch::randn({2, 3, 16, 9, 13});
  const torch::Tensor K = torch::tensor({{10.0, 0.0, 6.0}, {0.0, 10.0, 4.0}, {0.0, 0.0, 1.0}}).unsqueeze(0).repeat({2, 1, 1});
  const torch::Tensor T = torch::eye(4).unsqueeze(0).repeat({2, 1, 1});
  const AlignedVolume a = AlignVolume(volume, T, T, K, planes);
  EXPECT_EQ(a.mask.sizes(), (std::vector<int64_t>{2, 1, 16, 9, 13}));
  EXPECT_EQ(a.mask.min().item<float>(), 1.0f);
  EXPECT_LT((a.volume - volume).abs().max().item<float>(), 1e-4);
}

TEST(VolumeAlignment, SidewaysTranslationShiftsByThePredictedVoxels) {
  // fx = 10 px at 1/4 scale, plane depth 5 m: a camera moved by 1 m along x sees the previous volume
  // shifted by fx * 1 / 5 = 2 voxels at that plane. Current (u, i) samples previous (u + 2, i).
  const DepthPlanes planes(1.0, 16.0, 16);  // step 1 m, d_4 = 5 m
  const torch::Tensor volume = torch::randn({1, 2, 16, 6, 12});
  const torch::Tensor K = torch::tensor({{10.0, 0.0, 5.5}, {0.0, 10.0, 2.5}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  const AlignedVolume a = AlignVolume(volume, torch::eye(4).unsqueeze(0), Translation(1.0, 0, 0), K, planes);
  using torch::indexing::Slice;
  const int64_t i = 4;
  const torch::Tensor expected = volume.index({Slice(), Slice(), i, Slice(), Slice(2, 12)});
  const torch::Tensor got = a.volume.index({Slice(), Slice(), i, Slice(), Slice(0, 10)});
  EXPECT_LT((got - expected).abs().max().item<float>(), 1e-4);
  // The last two columns fall outside the previous frustum at that plane.
  EXPECT_EQ(a.mask.index({0, 0, i, Slice(), Slice(10, 12)}).sum().item<float>(), 0.0f);
  EXPECT_EQ(a.volume.index({0, Slice(), i, Slice(), Slice(10, 12)}).abs().sum().item<float>(), 0.0f);
}

TEST(VolumeAlignment, TranslationAlongTheOpticalAxisShiftsPlanes) {
  // The camera moved 2 m forward (2 planes of 1 m): the principal ray's plane i samples previous i + 2.
  const DepthPlanes planes(1.0, 16.0, 16);
  const torch::Tensor volume = torch::randn({1, 2, 16, 5, 7});
  const torch::Tensor K = torch::tensor({{10.0, 0.0, 3.0}, {0.0, 10.0, 2.0}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  const AlignedVolume a = AlignVolume(volume, torch::eye(4).unsqueeze(0), Translation(0, 0, 2.0), K, planes);
  using torch::indexing::Slice;
  const torch::Tensor expected = volume.index({0, Slice(), Slice(2, 16), 2, 3});
  const torch::Tensor got = a.volume.index({0, Slice(), Slice(0, 14), 2, 3});
  EXPECT_LT((got - expected).abs().max().item<float>(), 1e-4);
  EXPECT_EQ(a.mask.index({0, 0, Slice(14, 16), 2, 3}).sum().item<float>(), 0.0f);
}

TEST(VolumeAlignment, BehindTheCameraIsInvalid) {
  const DepthPlanes planes(1.0, 16.0, 16);
  const torch::Tensor volume = torch::ones({1, 1, 16, 4, 4});
  const torch::Tensor K = torch::tensor({{4.0, 0.0, 1.5}, {0.0, 4.0, 1.5}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  // The previous camera sits 30 m in front: every current voxel is behind it.
  const AlignedVolume a = AlignVolume(volume, Translation(0, 0, 30.0), torch::eye(4).unsqueeze(0), K, planes);
  EXPECT_EQ(a.mask.sum().item<float>(), 0.0f);
  EXPECT_EQ(a.volume.abs().sum().item<float>(), 0.0f);
}

}  // namespace
}  // namespace rayfusion

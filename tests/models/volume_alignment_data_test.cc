// The alignment against the datasets' conventions end to end: poses as the readers return them
// (camera-to-world, metres), K at the image size and the quarter-resolution volume grid.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>

#include "config/config_tree.h"
#include "core/config.h"
#include "data/sequence_dataset.h"
#include "geometry/depth_planes.h"
#include "models/volume_alignment.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

// Ground truth at the volume's quarter resolution: the pixel nearest to each voxel column's centre
// (full-resolution pixel 4 u + 1.5, see QuarterIntrinsics).
torch::Tensor QuarterDepth(const cv::Mat& depth_m) {
  const int h = depth_m.rows / 4, w = depth_m.cols / 4;
  torch::Tensor out = torch::zeros({h, w});
  auto a = out.accessor<float, 2>();
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) a[v][u] = depth_m.at<float>(4 * v + 2, 4 * u + 2);
  return out;
}

// One-hot volume 1 x 1 x D x h x w: 1 on the plane nearest each valid depth.
torch::Tensor OneHot(const torch::Tensor& depth_m, const DepthPlanes& planes) {
  const int64_t h = depth_m.size(0), w = depth_m.size(1);
  torch::Tensor volume = torch::zeros({1, 1, planes.size(), h, w});
  auto d = depth_m.accessor<float, 2>();
  auto vol = volume.accessor<float, 5>();
  for (int64_t v = 0; v < h; ++v)
    for (int64_t u = 0; u < w; ++u)
      if (d[v][u] > planes.depth_min_m() && d[v][u] < planes.depth_max_m()) vol[0][0][planes.Nearest(d[v][u])][v][u] = 1.0f;
  return volume;
}

// Median |depth of the aligned one-hot mass - GT| over voxels columns with mass and GT, metres.
// min_share: the share of voxel columns that must be scored (real GT has holes; warping leaves the frustum).
double MedianError(const torch::Tensor& aligned, const torch::Tensor& gt_m, const DepthPlanes& planes,
                   double min_share = 0.25) {
  const torch::Tensor depths = torch::arange(planes.size(), torch::kFloat32) * planes.step_m() + planes.depth_min_m();
  const torch::Tensor mass = aligned[0][0].sum(0);
  const torch::Tensor depth = (aligned[0][0] * depths.view({-1, 1, 1})).sum(0) / mass.clamp_min(1e-6);
  const torch::Tensor use = (mass > 0.5) & (gt_m > 0);
  EXPECT_GT(use.sum().item<int64_t>(), min_share * gt_m.numel());
  return (depth - gt_m).abs().masked_select(use).median().item<double>();
}

// Median errors (m) of the previous frame's GT volume against the current GT: aligned with the poses,
// not aligned, and aligned with the poses swapped.
struct AlignmentErrors {
  double aligned = 0, unaligned = 0, swapped = 0;
};

AlignmentErrors MeasureAlignment(const Frame& previous, const Frame& current, const DepthPlanes& planes,
                                 double min_share) {
  const torch::Tensor gt_previous = QuarterDepth(previous.gt_depth_m), gt_current = QuarterDepth(current.gt_depth_m);
  const torch::Tensor volume = OneHot(gt_previous, planes);
  const torch::Tensor K = QuarterIntrinsics(current.K.ToTensor().unsqueeze(0));
  const torch::Tensor T_previous = previous.cam_to_world.ToTensor().unsqueeze(0);
  const torch::Tensor T_current = current.cam_to_world.ToTensor().unsqueeze(0);
  AlignmentErrors e;
  e.aligned = MedianError(AlignVolume(volume, T_previous, T_current, K, planes).volume, gt_current, planes, min_share);
  e.unaligned = MedianError(volume, gt_current, planes, min_share);
  e.swapped = MedianError(AlignVolume(volume, T_current, T_previous, K, planes).volume, gt_current, planes, min_share);
  return e;
}

TEST(VolumeAlignmentOnData, PreviousGroundTruthLandsOnTheCurrentGroundTruth) {
  testing::TempDir dir;
  GenerateSyntheticDataset(testing::TinySyntheticOptions(1, 0, 0, 11, 128, 96), dir.path());
  const auto data = testing::OpenGenerated(dir.path());
  const Frame previous = data->LoadFrame(0, 0), current = data->LoadFrame(0, 10);
  ASSERT_GT((previous.cam_to_world.Matrix() - current.cam_to_world.Matrix()).ddot(
                previous.cam_to_world.Matrix() - current.cam_to_world.Matrix()), 0.01);
  const DepthPlanes planes(0.2, 8.0, 64);  // 12 cm planes
  const AlignmentErrors e = MeasureAlignment(previous, current, planes, 0.25);
  // Within a plane of the truth, and far better than ignoring the motion or inverting the poses.
  EXPECT_LT(e.aligned, planes.step_m()) << "unaligned " << e.unaligned << ", swapped poses " << e.swapped;
  EXPECT_LT(e.aligned, 0.5 * e.unaligned) << "unaligned " << e.unaligned;
  EXPECT_LT(e.aligned, 0.5 * e.swapped) << "swapped poses " << e.swapped;
}

// The same on the real HoloLens walk (ScanNet layout, half size as the recipe reads it): if the reader's pose
// convention or K were off, the previous volume would land beside the truth and fusion could not pay.
TEST(VolumeAlignmentOnData, RealWalkPreviousGroundTruthLandsOnTheCurrentGroundTruth) {
  RAYFUSION_REQUIRE_SHARED_DATA();
  Config cfg = DefaultConfig();
  cfg.Set("data.name", std::string("scannet"));
  cfg.Set("data.root", (testing::SharedDataDir() / "scannet").string());
  cfg.Set("data.resize.factor", 0.5);
  const auto data = BuildDataset(cfg, Split::kTrain);
  const DepthPlanes planes(0.2, 6.0, 64);  // 9 cm planes
  for (const int64_t gap : {1, 4, 10}) {
    // Real GT has holes and the view moves: fewer voxel columns are scored than on synthetic rooms.
    const AlignmentErrors e = MeasureAlignment(data->LoadFrame(0, 150), data->LoadFrame(0, 150 + gap), planes, 0.15);
    std::printf("gap %ld frames: median |aligned - GT| %.4f m, unaligned %.4f, swapped poses %.4f\n",
                static_cast<long>(gap), e.aligned, e.unaligned, e.swapped);
    EXPECT_LT(e.aligned, planes.step_m()) << "gap " << gap << ": unaligned " << e.unaligned << ", swapped " << e.swapped;
    if (gap >= 4) {
      EXPECT_LT(e.aligned, 0.5 * std::min(e.unaligned, e.swapped)) << "gap " << gap;
    }
  }
}

}  // namespace
}  // namespace rayfusion

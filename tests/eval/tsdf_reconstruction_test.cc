#include "eval/tsdf_reconstruction.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "core/file_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;

#define REQUIRE_OPEN3D()                                            \
  do {                                                              \
    if (!Open3DAvailable()) GTEST_SKIP() << Open3DMissingMessage(); \
  } while (0)

// The scene, rendered analytically: a wall at world z = 2 m and, for x < 0, a step at z = 1.5 m.
constexpr double kWallZ = 2.0, kStepZ = 1.5;
constexpr int kWidth = 64, kHeight = 48;

Intrinsics TestK() { return Intrinsics{50.0, 50.0, 31.5, 23.5}; }

Pose YawPose(double yaw_rad, const cv::Vec3d& t) {
  const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
  return Pose(cv::Matx33d(c, 0, s, 0, 1, 0, -s, 0, c), t);
}

// Four cameras looking roughly along +z, moved in x, y and z and turned by a few degrees.
std::vector<Pose> TestPoses() {
  return {YawPose(0.00, {0.0, 0.0, 0.0}), YawPose(0.08, {-0.2, 0.05, -0.1}), YawPose(-0.06, {0.2, -0.05, -0.2}),
          YawPose(0.03, {0.1, 0.1, 0.05})};
}

// z-depth (camera frame) of the nearest scene surface along each pixel's ray.
cv::Mat RenderDepth(const Intrinsics& K, const Pose& cam_to_world) {
  cv::Mat depth(kHeight, kWidth, CV_32F, cv::Scalar(0));
  const cv::Vec3d o = cam_to_world.t();
  for (int v = 0; v < kHeight; ++v) {
    for (int u = 0; u < kWidth; ++u) {
      const cv::Vec3d d = cam_to_world.R() * cv::Vec3d((u - K.cx_px) / K.fx_px, (v - K.cy_px) / K.fy_px, 1.0);
      if (d[2] <= 0) continue;
      // The ray's parameter is the z-depth because the camera-frame direction has z = 1.
      double best = (kWallZ - o[2]) / d[2];
      const double step = (kStepZ - o[2]) / d[2];
      if (step > 0 && o[0] + step * d[0] < 0) best = std::min(best, step);
      depth.at<float>(v, u) = static_cast<float>(best);
    }
  }
  return depth;
}

cv::Mat TestRgb() { return cv::Mat(kHeight, kWidth, CV_8UC3, cv::Scalar(200, 120, 40)); }

// depth_offset_m is added to every valid GT depth (scale 0 gives an all-invalid prediction).
TriangleMeshData FuseScene(const TsdfOptions& options, double depth_offset_m = 0.0, double depth_scale = 1.0) {
  TsdfFusion fusion(options);
  for (const Pose& pose : TestPoses()) {
    cv::Mat depth = RenderDepth(TestK(), pose);
    cv::Mat shifted = depth * depth_scale + depth_offset_m * depth_scale;
    shifted.setTo(0, depth <= 0);
    fusion.Integrate(TestRgb(), shifted, TestK(), pose);
  }
  EXPECT_EQ(fusion.frames(), 4);
  return fusion.ExtractMesh();
}

TEST(TsdfReconstruction, GroundTruthMeshLiesOnTheRenderedSurfaces) {
  REQUIRE_OPEN3D();
  const TriangleMeshData gt = FuseScene(TsdfOptions{});
  ASSERT_GT(gt.vertices.size(), 500u);
  EXPECT_EQ(gt.colors.size(), gt.vertices.size());
  EXPECT_GT(gt.triangles.size(), gt.vertices.size());
  std::vector<double> off;
  for (const auto& p : gt.vertices) off.push_back(std::min(std::abs(p[2] - kWallZ), std::abs(p[2] - kStepZ)));
  std::sort(off.begin(), off.end());
  // A wrong extrinsic (camera-to-world instead of world-to-camera) smears the frames apart.
  EXPECT_LT(off[off.size() / 2], 0.003) << "median distance of the mesh to the planes";
  EXPECT_LT(off[off.size() * 9 / 10], 0.01);
  // The colour of the frames reaches the vertices (RGB order, in [0, 1]).
  EXPECT_NEAR(gt.colors[gt.colors.size() / 2][0], 200 / 255.0, 0.02);
  EXPECT_NEAR(gt.colors[gt.colors.size() / 2][2], 40 / 255.0, 0.02);
}

TEST(TsdfReconstruction, IdenticalDepthGivesZeroDistancesAndFullFScore) {
  REQUIRE_OPEN3D();
  const TriangleMeshData a = FuseScene(TsdfOptions{}), b = FuseScene(TsdfOptions{});
  const ReconstructionMetrics m = CompareMeshes(a, b, TsdfOptions{});
  EXPECT_LT(m.accuracy_m, 1e-6);
  EXPECT_LT(m.completeness_m, 1e-6);
  EXPECT_LT(m.chamfer_m, 1e-6);
  EXPECT_DOUBLE_EQ(m.fscore, 1.0);
  EXPECT_EQ(m.pred_vertices, static_cast<int64_t>(a.vertices.size()));
  EXPECT_GT(m.pred_points, 100);
  EXPECT_LE(m.pred_points, m.pred_vertices) << "thinning never adds points";
}

TEST(TsdfReconstruction, DepthOffsetShowsAsDistanceAndFScoreAtFiveCentimetres) {
  REQUIRE_OPEN3D();
  const TsdfOptions options;  // 4 cm voxels, 12 cm truncation, F-score at 5 cm
  const TriangleMeshData gt = FuseScene(options);
  const ReconstructionMetrics near = CompareMeshes(FuseScene(options, 0.03), gt, options);
  EXPECT_NEAR(near.accuracy_m, 0.03, 0.005);
  EXPECT_NEAR(near.completeness_m, 0.03, 0.005);
  EXPECT_NEAR(near.chamfer_m, 0.5 * (near.accuracy_m + near.completeness_m), 1e-12);
  EXPECT_GT(near.precision, 0.95);
  EXPECT_GT(near.recall, 0.95);
  EXPECT_GT(near.fscore, 0.95);
  const ReconstructionMetrics far = CompareMeshes(FuseScene(options, 0.10), gt, options);
  EXPECT_NEAR(far.accuracy_m, 0.10, 0.01);
  EXPECT_NEAR(far.completeness_m, 0.10, 0.01);
  EXPECT_LT(far.fscore, 0.1);
  // A looser threshold accepts the same 10 cm error.
  TsdfOptions loose = options;
  loose.fscore_threshold_m = 0.2;
  EXPECT_GT(CompareMeshes(FuseScene(options, 0.10), gt, loose).fscore, 0.95);
}

TEST(TsdfReconstruction, EmptyPredictionScoresZeroAndEmptyGroundTruthIsAnError) {
  REQUIRE_OPEN3D();
  const TsdfOptions options;
  const TriangleMeshData gt = FuseScene(options);
  const TriangleMeshData empty = FuseScene(options, 0.0, /*depth_scale=*/0.0);
  EXPECT_TRUE(empty.vertices.empty());
  const ReconstructionMetrics m = CompareMeshes(empty, gt, options);
  EXPECT_EQ(m.pred_points, 0);
  EXPECT_EQ(m.precision, 0.0);
  EXPECT_EQ(m.recall, 0.0);
  EXPECT_EQ(m.fscore, 0.0);
  EXPECT_TRUE(std::isinf(m.accuracy_m) && std::isinf(m.completeness_m) && std::isinf(m.chamfer_m));
  EXPECT_NE(testing::ErrorMessageOf([&] { CompareMeshes(gt, empty, options); }).find("ground-truth mesh is empty"),
            std::string::npos);
  // Depth beyond max_depth_m is not integrated either.
  TsdfOptions short_range = options;
  short_range.max_depth_m = 1.0;
  EXPECT_TRUE(FuseScene(short_range).vertices.empty());
}

TEST(TsdfReconstruction, WritesBinaryPlyAtomicallyAndChecksItsInputs) {
  REQUIRE_OPEN3D();
  testing::TempDir dir;
  const TriangleMeshData gt = FuseScene(TsdfOptions{});
  WriteMeshPly(dir / "meshes" / "scene_gt.ply", gt);
  const std::string ply = ReadTextFile(dir / "meshes" / "scene_gt.ply");
  EXPECT_EQ(ply.rfind("ply\n", 0), 0u);
  EXPECT_NE(ply.find("format binary_little_endian"), std::string::npos);
  EXPECT_NE(ply.find("element vertex " + std::to_string(gt.vertices.size())), std::string::npos);
  EXPECT_NE(ply.find("element face " + std::to_string(gt.triangles.size())), std::string::npos);
  EXPECT_NE(ply.find("property uchar red"), std::string::npos);
  EXPECT_EQ(std::distance(fs::directory_iterator(dir / "meshes"), fs::directory_iterator{}), 1) << "no temporary left";
  EXPECT_NE(testing::ErrorMessageOf([&] { WriteMeshPly(dir / "scene.obj", gt); }).find("must end in .ply"), std::string::npos);

  TsdfFusion fusion(TsdfOptions{});
  const cv::Mat depth = RenderDepth(TestK(), Pose());
  EXPECT_NE(testing::ErrorMessageOf([&] { fusion.Integrate(cv::Mat(10, 10, CV_8UC3), depth, TestK(), Pose()); }).find("rgb must be"),
            std::string::npos);
  cv::Mat depth16;
  depth.convertTo(depth16, CV_16U);
  EXPECT_NE(testing::ErrorMessageOf([&] { fusion.Integrate(TestRgb(), depth16, TestK(), Pose()); }).find("CV_32F"), std::string::npos);
  EXPECT_EQ(fusion.frames(), 0);
  TsdfOptions thin;
  thin.truncation_m = 0.01;
  EXPECT_NE(testing::ErrorMessageOf([&] { TsdfFusion f(thin); }).find("truncation_m"), std::string::npos);
}

// Two sequences of the scene whose GT misses the left third of every image; the prediction is exact and
// dense. One frame has no pose.
std::vector<SequenceReconstruction> ReconstructTwoSequences(const TsdfOptions& options, const fs::path& mesh_dir) {
  SequenceReconstructions rec(options, mesh_dir);
  for (const char* id : {"scene/a", "scene/b"}) {
    int64_t index = 0;
    for (const Pose& pose : TestPoses()) {
      Frame f;
      f.sequence_id = id;
      f.frame_id = std::to_string(index);
      f.index = index++;
      f.rgb = TestRgb();
      f.K = TestK();
      f.cam_to_world = pose;
      const cv::Mat pred = RenderDepth(f.K, pose);
      f.gt_depth_m = pred.clone();
      f.gt_depth_m.colRange(0, kWidth / 3).setTo(0);
      f.has_pose = index != 2;
      rec.AddFrame(f, pred);
    }
  }
  return rec.Finish();
}

TEST(TsdfReconstruction, SequencesAreFusedApartAndMaskingThePredictionToGtRestoresPrecision) {
  REQUIRE_OPEN3D();
  testing::TempDir dir;
  const auto plain = ReconstructTwoSequences(TsdfOptions{}, dir / "meshes");
  ASSERT_EQ(plain.size(), 2u);
  EXPECT_EQ(plain[0].sequence_id, "scene/a");
  EXPECT_EQ(plain[1].sequence_id, "scene/b");
  for (const auto& s : plain) {
    EXPECT_TRUE(s.error.empty()) << s.error;
    EXPECT_EQ(s.frames_integrated, 3);
    EXPECT_EQ(s.frames_without_pose, 1);
    EXPECT_EQ(s.frames_without_gt, 0);
    // Exact depth: everything GT saw is reconstructed, but so are surfaces GT never saw.
    EXPECT_GT(s.metrics.recall, 0.99);
    EXPECT_LT(s.metrics.precision, 0.9);
    EXPECT_TRUE(fs::exists(s.pred_mesh) && fs::exists(s.gt_mesh)) << s.pred_mesh;
  }
  EXPECT_EQ(plain[0].pred_mesh, dir / "meshes" / "scene_a_pred.ply");
  EXPECT_DOUBLE_EQ(MeanReconstructionMetrics(plain).fscore, 0.5 * (plain[0].metrics.fscore + plain[1].metrics.fscore));

  TsdfOptions masked;
  masked.mask_pred_to_gt = true;
  const auto m = ReconstructTwoSequences(masked, "");
  ASSERT_EQ(m.size(), 2u);
  EXPECT_GT(m[0].metrics.precision, 0.99);
  EXPECT_GT(m[0].metrics.recall, 0.99);
  EXPECT_LT(m[0].metrics.accuracy_m, 0.005);
  EXPECT_TRUE(m[0].pred_mesh.empty()) << "no mesh folder, no meshes";
}

TEST(TsdfReconstruction, WithoutOpen3DEveryCallSaysHowToGetIt) {
  if (Open3DAvailable()) GTEST_SKIP() << "built with Open3D " << Open3DVersion();
  EXPECT_TRUE(Open3DVersion().empty());
  const std::string message = testing::ErrorMessageOf([] { TsdfFusion f(TsdfOptions{}); });
  EXPECT_NE(message.find("built without Open3D; install libopen3d-dev and reconfigure"), std::string::npos) << message;
}

}  // namespace
}  // namespace rayfusion

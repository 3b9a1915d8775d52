#include "data/synthetic_generator.h"

#include <opencv2/imgcodecs.hpp>

#include <filesystem>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "geometry/projection.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;

TEST(SyntheticGenerator, IntrinsicsFromFieldOfView) {
  SyntheticOptions o;
  o.width_px = 320;
  o.height_px = 240;
  o.hfov_deg = 90.0;
  const Intrinsics K = SyntheticIntrinsics(o);
  EXPECT_NEAR(K.fx_px, 160.0, 1e-9);
  EXPECT_EQ(K.fy_px, K.fx_px);
  EXPECT_EQ(K.cx_px, 159.5);
  EXPECT_EQ(K.cy_px, 119.5);
}

TEST(SyntheticGenerator, ScenesAreDeterministicAndDiffer) {
  SyntheticOptions o;
  o.frames_per_sequence = 10;
  const SyntheticScene a = MakeSyntheticScene(o, Split::kTrain, 1), b = MakeSyntheticScene(o, Split::kTrain, 1);
  const SyntheticScene c = MakeSyntheticScene(o, Split::kTrain, 2), t = MakeSyntheticScene(o, Split::kTest, 1);
  EXPECT_EQ(a.id, "synth_train_001");
  EXPECT_EQ(t.id, "synth_test_001");
  EXPECT_EQ(a.room_size_m, b.room_size_m);
  ASSERT_EQ(a.cam_to_world.size(), 10u);
  EXPECT_EQ(a.cam_to_world[7].Matrix(), b.cam_to_world[7].Matrix());
  EXPECT_NE(a.room_size_m, c.room_size_m);
  EXPECT_NE(a.room_size_m, t.room_size_m) << "test scenes are other rooms than train scenes";
  o.seed = 8;
  EXPECT_NE(MakeSyntheticScene(o, Split::kTrain, 1).room_size_m, a.room_size_m);
}

TEST(SyntheticGenerator, SmoothTrajectoryInsideTheRoomAwayFromObjects) {
  SyntheticOptions o;
  o.frames_per_sequence = 60;
  for (int64_t index = 0; index < 4; ++index) {
    const SyntheticScene s = MakeSyntheticScene(o, Split::kTrain, index);
    EXPECT_GE(s.objects.size(), 4u) << "most objects find a place";
    for (size_t i = 0; i < s.cam_to_world.size(); ++i) {
      const cv::Vec3d p = s.cam_to_world[i].t();
      for (int a = 0; a < 3; ++a) {
        EXPECT_GT(p[a], 0.3);
        EXPECT_LT(p[a], s.room_size_m[a] - 0.3);
      }
      for (const SyntheticObject& obj : s.objects) {
        const cv::Vec2d axis(obj.shape == SyntheticShape::kBox ? (obj.min_m[0] + obj.max_m[0]) / 2 : obj.centre_m[0],
                             obj.shape == SyntheticShape::kBox ? (obj.min_m[1] + obj.max_m[1]) / 2 : obj.centre_m[1]);
        const double reach = obj.shape == SyntheticShape::kBox
                                 ? std::hypot(obj.max_m[0] - axis[0], obj.max_m[1] - axis[1])
                                 : obj.radius_m;
        EXPECT_GT(cv::norm(cv::Vec2d(p[0], p[1]) - axis), reach + 0.3) << s.id << " frame " << i;
      }
      if (i > 0) {
        const Pose rel = RelativePose(s.cam_to_world[i - 1], s.cam_to_world[i]);
        EXPECT_NEAR(rel.TranslationNorm(), o.step_m, 0.02);
        EXPECT_LT(rel.RotationAngleRad(), 0.1) << "gentle rotation";
      }
    }
  }
}

TEST(SyntheticGenerator, RenderedFramesHaveDepthEverywhereAndTexture) {
  SyntheticOptions o;
  o.width_px = 80;
  o.height_px = 60;
  const SyntheticScene s = MakeSyntheticScene(o, Split::kVal, 0);
  cv::Mat rgb, depth;
  RenderSyntheticFrame(s, SyntheticIntrinsics(o), s.cam_to_world[0], 80, 60, &rgb, &depth);
  ASSERT_EQ(rgb.type(), CV_8UC3);
  ASSERT_EQ(depth.type(), CV_32F);
  double min_depth, max_depth;
  cv::minMaxLoc(depth, &min_depth, &max_depth);
  EXPECT_GT(min_depth, 0.1);
  EXPECT_LT(max_depth, std::sqrt(3.0) * o.room_max_m);
  cv::Scalar mean, stddev;
  cv::meanStdDev(rgb, mean, stddev);
  for (int c = 0; c < 3; ++c) EXPECT_GT(stddev[c], 10.0) << "textured, shaded colour";
}

TEST(SyntheticGenerator, WritesTheScanNetLayoutDeterministicallyAndResumes) {
  testing::TempDir a, b;
  const SyntheticOptions o = testing::SmallSyntheticOptions(/*train=*/2, /*frames=*/4);
  const SyntheticReport first = GenerateSyntheticDataset(o, a.path());
  EXPECT_EQ(first.scenes_written, 3);
  EXPECT_EQ(first.frames_written, 12);
  GenerateSyntheticDataset(o, b.path());
  for (const char* split : {"train", "val", "test"})
    EXPECT_TRUE(fs::exists(a / (std::string("scannetv2_") + split + ".txt"))) << split;
  EXPECT_EQ(ReadLines(a / "scannetv2_train.txt"), (std::vector<std::string>{"synth_train_000", "synth_train_001"}));
  EXPECT_EQ(ReadLines(a / "scannetv2_test.txt"), (std::vector<std::string>{"synth_test_000"}));
  EXPECT_TRUE(ReadLines(a / "scannetv2_val.txt").empty());
  const fs::path scene = a / "scans/synth_train_001";
  for (const char* file : {"color/0.jpg", "color/3.jpg", "depth/3.png", "pose/3.txt", "intrinsic/intrinsic_color.txt",
                           "intrinsic/intrinsic_depth.txt", "intrinsic/extrinsic_color.txt",
                           "intrinsic/extrinsic_depth.txt"})
    EXPECT_TRUE(fs::exists(scene / file)) << file;
  EXPECT_FALSE(fs::exists(scene / "color/4.jpg"));
  EXPECT_EQ(ReadNumbers(scene / "pose/2.txt", 16).size(), 16u);
  const Intrinsics K = Intrinsics::FromFile((scene / "intrinsic/intrinsic_depth.txt").string());
  EXPECT_NEAR(K.fx_px, SyntheticIntrinsics(o).fx_px, 1e-6);
  const cv::Mat depth = cv::imread((scene / "depth/1.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(depth.type(), CV_16U);
  EXPECT_EQ(depth.cols, 64);
  EXPECT_EQ(depth.rows, 48);
  // The scannet reader loads every split of it.
  const auto test_split = testing::OpenGenerated(a.path(), Split::kTest);
  ASSERT_EQ(test_split->NumSequences(), 1);
  EXPECT_EQ(test_split->Sequence(0).id, "synth_test_000");
  EXPECT_EQ(test_split->Sequence(0).num_frames, 4);
  const Frame frame = test_split->LoadFrame(0, 3);
  EXPECT_EQ(frame.width(), 64);
  EXPECT_NEAR(frame.K.fx_px, SyntheticIntrinsics(o).fx_px, 1e-6);
  EXPECT_EQ(testing::OpenGenerated(a.path(), Split::kTrain)->NumSequences(), 2);
  // Same options: byte-identical files.
  for (const char* file : {"color/2.jpg", "depth/2.png", "pose/2.txt"})
    EXPECT_EQ(ReadTextFile(scene / file), ReadTextFile(b / "scans/synth_train_001" / file)) << file;

  // Re-running skips the complete scenes without touching them; other options redo them.
  const auto stamp = fs::last_write_time(scene / "depth/2.png");
  const SyntheticReport again = GenerateSyntheticDataset(o, a.path());
  EXPECT_EQ(again.scenes_written, 0);
  EXPECT_EQ(again.scenes_skipped, 3);
  EXPECT_EQ(fs::last_write_time(scene / "depth/2.png"), stamp);
  fs::remove(a / "scans/synth_train_000/synthetic_scene.txt");  // as if interrupted mid-scene
  SyntheticOptions more = o;
  more.num_train_sequences = 3;
  const SyntheticReport extended = GenerateSyntheticDataset(more, a.path());
  EXPECT_EQ(extended.scenes_written, 2);
  EXPECT_EQ(extended.scenes_skipped, 2);
  EXPECT_EQ(ReadLines(a / "scannetv2_train.txt").size(), 3u);
  more.frames_per_sequence = 2;
  EXPECT_EQ(GenerateSyntheticDataset(more, a.path()).scenes_written, 4);
  EXPECT_FALSE(fs::exists(scene / "color/3.jpg")) << "a redone scene holds only its new frames";
}

TEST(SyntheticGenerator, DepthAndPosesAreGeometricallyExact) {
  testing::TempDir dir;
  SyntheticOptions o = testing::SmallSyntheticOptions(/*train=*/2, /*frames=*/6, 160, 120);
  GenerateSyntheticDataset(o, dir.path());
  const auto dataset = testing::OpenGenerated(dir.path());
  for (int64_t s = 0; s < dataset->NumSequences(); ++s) {
    const Frame f0 = dataset->LoadFrame(s, 0);
    for (int64_t j : {1, 5}) {
      const Frame fj = dataset->LoadFrame(s, j);
      const ReprojectionStats stats =
          ReprojectDepth(f0.gt_depth_m, f0.K, f0.cam_to_world, fj.gt_depth_m, fj.K, fj.cam_to_world, 1);
      SCOPED_TRACE(StrCat(dataset->Sequence(s).id, " frame 0 -> ", j));
      EXPECT_GT(stats.num_compared, 160 * 120 / 3);
      EXPECT_LT(stats.median_relative_error, 0.002);
      // Control: a wrong pose (10 cm further along the viewing direction) breaks the agreement.
      const cv::Matx33d& R = fj.cam_to_world.R();
      const Pose shifted(R, fj.cam_to_world.t() + 0.1 * cv::Vec3d(R(0, 2), R(1, 2), R(2, 2)));
      EXPECT_GT(ReprojectDepth(f0.gt_depth_m, f0.K, f0.cam_to_world, fj.gt_depth_m, fj.K, shifted, 1)
                    .median_relative_error,
                0.005);
    }
  }
}

TEST(SyntheticOptions, FromConfigAndBadRoomRange) {
  Config cfg = DefaultConfig();
  cfg.Set("synthetic.width", int64_t{64});
  cfg.Set("synthetic.seed", int64_t{12});
  const SyntheticOptions o = ReadOptions<SyntheticOptions>(cfg);
  EXPECT_EQ(o.width_px, 64);
  EXPECT_EQ(o.seed, 12u);
  cfg.Set("synthetic.room_min_m", 7.0);
  EXPECT_THROW(ReadOptions<SyntheticOptions>(cfg), Error);
}

}  // namespace
}  // namespace rayfusion

#include "data/scannet_reader.h"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/config.h"
#include "data/synthetic_generator.h"
#include "geometry/projection.h"
#include "support/pipeline_test_dataset.h"
#include "support/reader_test_util.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::ExpectErrorContaining;
using testing::TempDir;

// Colour 64x48 with its own K, depth 32x24 with intrinsic_depth: the two-resolution ScanNet export.
constexpr int kColorW = 64, kColorH = 48, kDepthW = 32, kDepthH = 24;

std::string K4x4(double fx, double fy, double cx, double cy) {
  return StrCat(fx, " 0 ", cx, " 0\n0 ", fy, " ", cy, " 0\n0 0 1 0\n0 0 0 1\n");
}

uint16_t DepthMm(int frame, int u, int v) { return static_cast<uint16_t>(1000 + 100 * frame + 7 * u + 3 * v); }

// Writes scene `id` with frames 0..n-1 (ids not zero-padded). Colour is a per-frame solid colour so the
// resize can be checked exactly.
void WriteScene(const fs::path& root, const std::string& id, int n) {
  const fs::path dir = root / "scans" / id;
  testing::WriteFile(dir / "intrinsic" / "intrinsic_color.txt", K4x4(60, 60, 31.5, 23.5));
  testing::WriteFile(dir / "intrinsic" / "intrinsic_depth.txt", K4x4(30, 30, 15.5, 11.5));
  for (int i = 0; i < n; ++i) {
    cv::Mat depth(kDepthH, kDepthW, CV_16UC1);
    for (int v = 0; v < kDepthH; ++v)
      for (int u = 0; u < kDepthW; ++u) depth.at<uint16_t>(v, u) = DepthMm(i, u, v);
    depth.at<uint16_t>(0, 0) = 0;  // an invalid pixel
    testing::WriteImage(dir / "depth" / StrCat(i, ".png"), depth);
    testing::WriteImage(dir / "color" / StrCat(i, ".png"), cv::Mat(kColorH, kColorW, CV_8UC3, cv::Scalar(10, 20 + i, 200)));
    testing::WritePoseFile(dir / "pose" / StrCat(i, ".txt"), testing::TestPose(0.01 * i, {0.1 * i, 0, 0}));
  }
}

Config TestConfig(const fs::path& root) { return testing::ReaderConfig("scannet", root); }

TEST(ScanNetReader, ReadsTwoResolutionExportSortedNumerically) {
  TempDir dir;
  WriteScene(dir.path(), "scene0000_00", 12);
  ScanNetReader reader(TestConfig(dir.path()), Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 1);
  EXPECT_EQ(reader.Sequence(0).id, "scene0000_00");
  ASSERT_EQ(reader.Sequence(0).num_frames, 12);
  // No split file: every scene, with a note saying so.
  ASSERT_FALSE(reader.Notes().empty());
  EXPECT_NE(reader.Notes()[0].find("does not exist"), std::string::npos) << reader.Notes()[0];

  // Frame 10 comes after frame 9 (numeric order, not "10" < "2").
  EXPECT_EQ(reader.LoadFrame(0, 9).frame_id, "9");
  const Frame f = reader.LoadFrame(0, 10);
  EXPECT_EQ(f.frame_id, "10");
  EXPECT_EQ(f.index, 10);
  EXPECT_EQ(f.sequence_id, "scene0000_00");
  // Colour resized to the depth resolution; K is intrinsic_depth, not intrinsic_color.
  ASSERT_EQ(f.rgb.type(), CV_8UC3);
  EXPECT_EQ(f.rgb.size(), cv::Size(kDepthW, kDepthH));
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(5, 5), cv::Vec3b(200, 30, 10)) << "RGB order after the resize";
  EXPECT_DOUBLE_EQ(f.K.fx_px, 30);
  EXPECT_DOUBLE_EQ(f.K.cx_px, 15.5);
  EXPECT_DOUBLE_EQ(f.K.cy_px, 11.5);
  // Depth in metres from millimetres, 0 kept invalid; no sparse input.
  ASSERT_EQ(f.gt_depth_m.type(), CV_32FC1);
  EXPECT_EQ(f.gt_depth_m.size(), cv::Size(kDepthW, kDepthH));
  EXPECT_EQ(f.gt_depth_m.at<float>(0, 0), 0.0f);
  EXPECT_NEAR(f.gt_depth_m.at<float>(5, 7), DepthMm(10, 7, 5) / 1000.0, 1e-6);
  ASSERT_EQ(f.sparse_depth_m.type(), CV_32FC1);
  EXPECT_EQ(f.sparse_depth_m.size(), f.gt_depth_m.size());
  EXPECT_EQ(cv::countNonZero(f.sparse_depth_m), 0);
  EXPECT_TRUE(f.has_pose);
  EXPECT_NEAR(f.cam_to_world.t()[0], 1.0, 1e-9);
}

TEST(ScanNetReader, SameSizeColourIsNotResized) {
  TempDir dir;
  WriteScene(dir.path(), "s", 2);
  testing::WriteImage(dir / "scans/s/color/1.png", cv::Mat(kDepthH, kDepthW, CV_8UC3, cv::Scalar(1, 2, 3)));
  ScanNetReader reader(TestConfig(dir.path()), Split::kTrain);
  const Frame f = reader.LoadFrame(0, 1);
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(3, 2, 1));
  EXPECT_DOUBLE_EQ(f.K.fx_px, 30);
}

TEST(ScanNetReader, JpegColourAndPilStyleDepth) {
  TempDir dir;
  WriteScene(dir.path(), "s", 2);
  fs::remove(dir / "scans/s/color/0.png");
  testing::WriteImage(dir / "scans/s/color/0.jpg", cv::Mat(kColorH, kColorW, CV_8UC3, cv::Scalar(10, 20, 200)));
  cv::Mat depth(kDepthH, kDepthW, CV_16UC1, cv::Scalar(4321));
  testing::WritePilStylePng16(dir / "scans/s/depth/0.png", depth);
  ScanNetReader reader(TestConfig(dir.path()), Split::kTrain);
  const Frame f = reader.LoadFrame(0, 0);
  EXPECT_NEAR(f.gt_depth_m.at<float>(3, 3), 4.321, 1e-6);
  const cv::Vec3b c = f.rgb.at<cv::Vec3b>(10, 10);
  EXPECT_NEAR(c[0], 200, 3);
  EXPECT_NEAR(c[2], 10, 3);
}

TEST(ScanNetReader, InvalidPosesAreSkippedAndCounted) {
  TempDir dir;
  WriteScene(dir.path(), "s", 6);
  testing::WriteFile(dir / "scans/s/pose/2.txt", "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n");
  testing::WriteFile(dir / "scans/s/pose/4.txt", "2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n");  // scaled: not rigid
  testing::WriteFile(dir / "scans/s/pose/5.txt", "nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  Config cfg = TestConfig(dir.path());
  ScanNetReader reader(cfg, Split::kTrain);
  ASSERT_EQ(reader.Sequence(0).num_frames, 3);
  EXPECT_EQ(reader.LoadFrame(0, 2).frame_id, "3");
  EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {"scene s: skipped 3 frames: ", "pose/2.txt", "pose/5.txt",
                                                          "NaN or infinity", "not orthonormal"}))
      << testing::Join(reader.Notes());

  cfg.Set("data.bad_frame_policy", std::string("error"));
  ExpectErrorContaining([&] { ScanNetReader r(cfg, Split::kTrain); }, {"pose/2.txt", "NaN or infinity"});
}

// A frame whose depth, colour or pose file is missing is skipped with a note naming the file (it used to
// vanish without a word when its depth png was the one missing), or an error with bad_frame_policy=error.
TEST(ScanNetReader, FrameMissingAFileIsSkippedWithANoteNamingIt) {
  for (const std::string missing : {"depth/3.png", "color/3.png", "pose/3.txt"}) {
    SCOPED_TRACE(missing);
    TempDir dir;
    WriteScene(dir.path(), "s", 10);
    fs::remove(dir / "scans/s" / missing);
    Config cfg = TestConfig(dir.path());
    ScanNetReader reader(cfg, Split::kTrain);
    ASSERT_EQ(reader.Sequence(0).num_frames, 9);
    EXPECT_EQ(reader.LoadFrame(0, 3).frame_id, "4");
    const std::string named = missing.substr(0, missing.find('.') + 1);  // colour names 3.jpg, nor 3.png
    EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {"scene s: skipped 1 frame: ", named, "does not exist"}))
        << testing::Join(reader.Notes());
    cfg.Set("data.bad_frame_policy", std::string("error"));
    ExpectErrorContaining([&] { ScanNetReader r(cfg, Split::kTrain); }, {named, "does not exist", "bad_frame_policy"});
  }
  // Many skips: a few named, the rest counted.
  TempDir dir;
  WriteScene(dir.path(), "s", 12);
  for (int i = 2; i < 9; ++i) fs::remove(dir / "scans/s/depth" / StrCat(i, ".png"));
  ScanNetReader reader(TestConfig(dir.path()), Split::kTrain);
  EXPECT_EQ(reader.Sequence(0).num_frames, 5);
  EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {"skipped 7 frames: ", "depth/2.png", "depth/4.png", "and 4 more"}))
      << testing::Join(reader.Notes());
}

TEST(ScanNetReader, SplitFilesStepAndCaps) {
  TempDir dir;
  WriteScene(dir.path(), "scene_a", 7);
  WriteScene(dir.path(), "scene_b", 7);
  WriteScene(dir.path(), "scene_c", 3);
  testing::WriteFile(dir / "scannetv2_train.txt", "scene_b\nscene_a\n");
  Config cfg = TestConfig(dir.path());
  cfg.Set("data.train_split", std::string("scannetv2_train.txt"));
  {
    ScanNetReader reader(cfg, Split::kTrain);
    ASSERT_EQ(reader.NumSequences(), 2);
    EXPECT_EQ(reader.Sequence(0).id, "scene_b");
    EXPECT_EQ(reader.Sequence(1).id, "scene_a");
    EXPECT_TRUE(reader.Notes().empty());
  }
  cfg.Set("data.frame_step", int64_t{3});
  cfg.Set("data.max_sequences", int64_t{1});
  {
    ScanNetReader reader(cfg, Split::kTrain);
    ASSERT_EQ(reader.NumSequences(), 1);
    ASSERT_EQ(reader.Sequence(0).num_frames, 3);  // 0, 3, 6
    EXPECT_EQ(reader.LoadFrame(0, 2).frame_id, "6");
    EXPECT_EQ(reader.LoadFrame(0, 1).index, 1);
  }
  cfg.Set("data.max_frames_per_sequence", int64_t{2});
  EXPECT_EQ(ScanNetReader(cfg, Split::kTrain).Sequence(0).num_frames, 2);

  // A split naming a scene that does not exist names the file and the scene.
  testing::WriteFile(dir / "scannetv2_val.txt", "scene_a\nscene_zz\n");
  cfg.Set("data.val_split", std::string("scannetv2_val.txt"));
  ExpectErrorContaining([&] { ScanNetReader r(cfg, Split::kVal); }, {"scannetv2_val.txt", "scene_zz"});
}

TEST(ScanNetReader, BadFilesAreErrorsNamingThem) {
  TempDir dir;
  // Empty root / no scans folder.
  ExpectErrorContaining([&] { ScanNetReader r(TestConfig(dir / "nowhere"), Split::kTrain); }, {"nowhere", "does not exist"});
  ExpectErrorContaining([&] { ScanNetReader r(TestConfig(dir.path()), Split::kTrain); }, {"scans", "does not exist"});

  WriteScene(dir.path(), "s", 8);
  const Config cfg = TestConfig(dir.path());
  testing::WriteImage(dir / "scans/s/depth/1.png", cv::Mat(kDepthH, kDepthW, CV_8UC1, cv::Scalar(9)));
  testing::WriteImage(dir / "scans/s/depth/2.png", cv::Mat(kDepthH, kDepthW, CV_16UC3, cv::Scalar(9, 9, 9)));
  testing::WriteImage(dir / "scans/s/depth/3.png", cv::Mat(kDepthH + 2, kDepthW, CV_16UC1, cv::Scalar(9)));
  testing::WriteFile(dir / "scans/s/color/4.png", "\x89PNG garbage garbage garbage");
  testing::TruncateFile(dir / "scans/s/depth/5.png", 0.6);
  testing::WriteFile(dir / "scans/s/pose/6.txt", "1 0 0\n");
  ScanNetReader reader(cfg, Split::kTrain);
  EXPECT_NO_THROW(reader.LoadFrame(0, 0));
  ExpectErrorContaining([&] { reader.LoadFrame(0, 1); }, {"depth/1.png", "8-bit"});
  ExpectErrorContaining([&] { reader.LoadFrame(0, 2); }, {"depth/2.png", "channels"});
  ExpectErrorContaining([&] { reader.LoadFrame(0, 3); }, {"depth/3.png", "32x26"});
  ExpectErrorContaining([&] { reader.LoadFrame(0, 4); }, {"color/4.png"});
  ExpectErrorContaining([&] { reader.LoadFrame(0, 5); }, {"depth/5.png", "truncated"});
  ExpectErrorContaining([&] { reader.LoadFrame(0, 99); }, {"out of range"});
  // A pose with too few numbers is invalid: skipped (counted) by default.
  EXPECT_EQ(reader.Sequence(0).num_frames, 7);

  fs::remove(dir / "scans/s/intrinsic/intrinsic_depth.txt");
  ExpectErrorContaining([&] { ScanNetReader r(cfg, Split::kTrain); }, {"intrinsic_depth.txt", "does not exist"});
}

TEST(ScanNetReader, ReadsTheSyntheticGeneratorsOutput) {
  TempDir dir;
  SyntheticOptions o = testing::TinySyntheticOptions(2, 1, 1, 4, 48, 36);
  o.num_objects = 2;
  GenerateSyntheticDataset(o, dir.path());
  Config cfg = TestConfig(dir.path());
  cfg.Set("data.train_split", std::string("scannetv2_train.txt"));
  cfg.Set("data.val_split", std::string("scannetv2_val.txt"));
  ScanNetReader train(cfg, Split::kTrain);
  ASSERT_EQ(train.NumSequences(), 2);
  EXPECT_EQ(train.Sequence(0).id, SyntheticSceneId(Split::kTrain, 0));
  EXPECT_TRUE(train.Notes().empty());
  EXPECT_EQ(train.TotalFrames(), 8);
  ScanNetReader val(cfg, Split::kVal);
  ASSERT_EQ(val.NumSequences(), 1);
  EXPECT_EQ(val.Sequence(0).id, SyntheticSceneId(Split::kVal, 0));
  const Frame a = train.LoadFrame(1, 0), b = train.LoadFrame(1, 2);
  EXPECT_EQ(a.rgb.size(), cv::Size(48, 36));
  EXPECT_NEAR(a.K.fx_px, SyntheticIntrinsics(o).fx_px, 1e-4);
  const ReprojectionStats s = ReprojectDepth(a.gt_depth_m, a.K, a.cam_to_world, b.gt_depth_m, b.K, b.cam_to_world, 1);
  EXPECT_GT(s.num_compared, 200);
  EXPECT_LT(s.median_relative_error, 0.01);
}

TEST(ScanNetReader, RealSample) {
  RAYFUSION_REQUIRE_SHARED_DATA();
  const Config cfg = TestConfig(testing::SharedDataDir() / "scannet");
  ScanNetReader reader(cfg, Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 1);
  EXPECT_EQ(reader.Sequence(0).id, "hololens_000");
  ASSERT_EQ(reader.Sequence(0).num_frames, 200);
  const Frame a = reader.LoadFrame(0, 0);
  const Frame b = reader.LoadFrame(0, 3);
  EXPECT_EQ(a.rgb.size(), cv::Size(540, 360));
  EXPECT_EQ(a.gt_depth_m.size(), cv::Size(540, 360));
  const double valid = cv::countNonZero(a.gt_depth_m > 0) / double(a.gt_depth_m.total());
  EXPECT_GT(valid, 0.6);
  EXPECT_LT(valid, 0.85);
  EXPECT_NEAR(a.K.fx_px, 495.567757, 1e-6);
  EXPECT_EQ(b.frame_id, "3");
  const ReprojectionStats s = ReprojectDepth(a.gt_depth_m, a.K, a.cam_to_world, b.gt_depth_m, b.K, b.cam_to_world);
  EXPECT_GT(s.num_compared, 10000);
  EXPECT_LT(s.median_relative_error, 0.01) << "pose convention: camera-to-world";
  std::printf("hololens_000 frame 0 -> 3: GT median relative error %.4f (%lld compared)\n", s.median_relative_error,
              static_cast<long long>(s.num_compared));
  // The inverse convention must fail the same check (so the check can fail at all).
  const ReprojectionStats wrong =
      ReprojectDepth(a.gt_depth_m, a.K, a.cam_to_world.Inverse(), b.gt_depth_m, b.K, b.cam_to_world.Inverse());
  EXPECT_GT(wrong.median_relative_error, 0.01);
}

}  // namespace
}  // namespace rayfusion

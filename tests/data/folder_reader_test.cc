#include "data/folder_reader.h"

#include <gtest/gtest.h>

#include "core/config.h"
#include "core/option_binder.h"
#include "eval/depth_visualization.h"
#include "support/reader_test_util.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::ExpectErrorContaining;
using testing::TempDir;

constexpr int kW = 16, kH = 12;

// A recording with frames named frame<i> (natural order: frame2 before frame10), sparse in mm.
void WriteRecording(const fs::path& dir, const std::vector<int>& ids, bool with_gt) {
  testing::WriteFile(dir / "K.txt", "14 0 7.5\n0 15 5.5\n0 0 1\n");
  for (int i : ids) {
    const std::string stem = StrCat("frame", i);
    testing::WriteImage(dir / "rgb" / (stem + (i % 2 ? ".jpg" : ".png")), cv::Mat(kH, kW, CV_8UC3, cv::Scalar(50, 60, 70)));
    cv::Mat sparse(kH, kW, CV_16UC1, cv::Scalar(0));
    sparse.at<uint16_t>(4, 5) = static_cast<uint16_t>(1000 + i);  // mm
    testing::WriteImage(dir / "sparse" / (stem + ".png"), sparse);
    if (with_gt) testing::WriteImage(dir / "gt" / (stem + ".png"), cv::Mat(kH, kW, CV_16UC1, cv::Scalar(512)));
  }
}

Config TestConfig(const fs::path& root) {
  Config cfg = testing::ReaderConfig("folder", root);
  cfg.Set("data.folder.sparse_scale", 1000.0);
  cfg.Set("data.folder.gt_scale", 256.0);
  return cfg;
}

TEST(FolderReader, PairsByStemInNaturalOrderWithMatrixPoses) {
  TempDir dir;
  WriteRecording(dir.path(), {10, 2, 1}, true);
  std::string poses;
  for (int k = 0; k < 3; ++k) poses += StrCat("1 0 0 ", k, " 0 1 0 0 0 0 1 0 0 0 0 1\n");
  testing::WriteFile(dir / "poses.txt", "# camera-to-world, row-major\n" + poses);
  FolderReader reader(TestConfig(dir.path()), Split::kTest);
  ASSERT_EQ(reader.NumSequences(), 1);
  ASSERT_EQ(reader.Sequence(0).num_frames, 3);
  EXPECT_EQ(reader.LoadFrame(0, 0).frame_id, "frame1");
  const Frame f = reader.LoadFrame(0, 1);
  EXPECT_EQ(f.frame_id, "frame2");
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(2, 2), cv::Vec3b(70, 60, 50));
  EXPECT_FLOAT_EQ(f.sparse_depth_m.at<float>(4, 5), 1.002f);
  EXPECT_EQ(cv::countNonZero(f.sparse_depth_m), 1);
  EXPECT_FLOAT_EQ(f.gt_depth_m.at<float>(0, 0), 2.0f);
  EXPECT_DOUBLE_EQ(f.K.fy_px, 15);
  EXPECT_TRUE(f.has_pose);
  EXPECT_DOUBLE_EQ(f.cam_to_world.t()[0], 1.0);
  EXPECT_EQ(reader.LoadFrame(0, 2).frame_id, "frame10");
  EXPECT_DOUBLE_EQ(reader.LoadFrame(0, 2).cam_to_world.t()[0], 2.0);
}

// `rayfusion infer` writes depth/<stem>.png that the folder reader reads back as the same metres with both
// their defaults: one's output can be another run's gt/ or sparse/.
TEST(FolderReader, ReadsWhatInferWritesWithTheDefaultScales) {
  TempDir dir;
  WriteRecording(dir.path(), {0}, true);
  const Config defaults = DefaultConfig();
  const double infer_scale = ReadOptions<VisualizationOptions>(defaults).depth_png_scale;
  EXPECT_EQ(infer_scale, defaults.GetDouble("data.folder.gt_scale"));
  EXPECT_EQ(infer_scale, defaults.GetDouble("data.folder.sparse_scale"));
  cv::Mat depth_m(kH, kW, CV_32F, cv::Scalar(2.345f));
  depth_m.at<float>(3, 3) = 7.5f;
  WriteDepthPng16((dir / "gt" / "frame0.png").string(), depth_m, infer_scale);
  cv::Mat sparse_m = cv::Mat::zeros(kH, kW, CV_32F);
  sparse_m.at<float>(4, 5) = 1.25f;
  WriteDepthPng16((dir / "sparse" / "frame0.png").string(), sparse_m, infer_scale);
  FolderReader reader(testing::ReaderConfig("folder", dir.path()), Split::kTest);
  const Frame f = reader.LoadFrame(0, 0);
  EXPECT_NEAR(f.gt_depth_m.at<float>(0, 0), 2.345f, 0.5 / infer_scale);
  EXPECT_NEAR(f.gt_depth_m.at<float>(3, 3), 7.5f, 0.5 / infer_scale);
  EXPECT_NEAR(f.sparse_depth_m.at<float>(4, 5), 1.25f, 0.5 / infer_scale);
  EXPECT_EQ(cv::countNonZero(f.sparse_depth_m), 1);
}

TEST(FolderReader, TumPosesPerFramePosesAndNone) {
  TempDir dir;
  WriteRecording(dir.path(), {0, 1}, false);
  // TUM: t x y z qx qy qz qw; a 90 degree turn about z in the second line.
  testing::WriteFile(dir / "poses.txt", "# timestamp tx ty tz qx qy qz qw\n100.0 1 2 3 0 0 0 1\n100.1 0 0 0 0 0 0.7071067811865476 0.7071067811865476\n");
  {
    FolderReader reader(TestConfig(dir.path()), Split::kTrain);
    const Frame a = reader.LoadFrame(0, 0);
    EXPECT_TRUE(a.gt_depth_m.empty());
    EXPECT_NEAR(cv::norm(a.cam_to_world.t() - cv::Vec3d(1, 2, 3)), 0, 1e-12);
    const Frame b = reader.LoadFrame(0, 1);
    EXPECT_NEAR(cv::norm(b.cam_to_world.R() * cv::Vec3d(1, 0, 0) - cv::Vec3d(0, 1, 0)), 0, 1e-9);
  }
  Config matrix = TestConfig(dir.path());
  matrix.Set("data.folder.pose_format", std::string("matrix"));
  ExpectErrorContaining([&] { FolderReader r(matrix, Split::kTrain); }, {"poses.txt entry 1", "8 numbers"});

  fs::remove(dir / "poses.txt");
  {
    FolderReader reader(TestConfig(dir.path()), Split::kTrain);
    EXPECT_FALSE(reader.LoadFrame(0, 0).has_pose);
    ASSERT_EQ(reader.Notes().size(), 1u);
    EXPECT_NE(reader.Notes()[0].find("has_pose = false"), std::string::npos);
  }
  testing::WritePoseFile(dir / "poses" / "frame0.txt", Pose(cv::Matx33d::eye(), cv::Vec3d(0, 0, 4)));
  {
    FolderReader reader(TestConfig(dir.path()), Split::kTrain);
    EXPECT_EQ(reader.Sequence(0).num_frames, 1);
    EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {"skipped 1 frame", "poses/frame1.txt", "does not exist"}))
        << testing::Join(reader.Notes());
  }
  Config strict = TestConfig(dir.path());
  strict.Set("data.bad_frame_policy", std::string("error"));
  ExpectErrorContaining([&] { FolderReader r(strict, Split::kTrain); }, {"poses/frame1.txt", "does not exist"});
  testing::WritePoseFile(dir / "poses" / "frame1.txt", Pose(cv::Matx33d::eye(), cv::Vec3d(0, 0, 5)), true);
  FolderReader reader(TestConfig(dir.path()), Split::kTrain);
  EXPECT_DOUBLE_EQ(reader.LoadFrame(0, 1).cam_to_world.t()[2], 5.0);
}

TEST(FolderReader, SubfoldersAreSequences) {
  TempDir dir;
  WriteRecording(dir / "walk_b", {0, 1, 2}, false);
  WriteRecording(dir / "walk_a", {0}, false);
  fs::create_directories(dir / "notes");  // no K.txt: not a recording
  Config cfg = TestConfig(dir.path());
  FolderReader reader(cfg, Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 2);
  EXPECT_EQ(reader.Sequence(0).id, "walk_a");
  EXPECT_EQ(reader.Sequence(1).id, "walk_b");
  cfg.Set("data.max_sequences", int64_t{1});
  cfg.Set("data.frame_step", int64_t{2});
  FolderReader capped(cfg, Split::kTrain);
  ASSERT_EQ(capped.NumSequences(), 1);
  EXPECT_EQ(capped.Sequence(0).num_frames, 1);
}

TEST(FolderReader, BadInputNamesTheFile) {
  TempDir dir;
  ExpectErrorContaining([&] { FolderReader r(TestConfig(dir.path()), Split::kTrain); }, {"K.txt", "never guessed"});
  WriteRecording(dir.path(), {0, 1, 2}, true);
  testing::WriteFile(dir / "poses.txt", "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n");
  ExpectErrorContaining([&] { FolderReader r(TestConfig(dir.path()), Split::kTrain); }, {"poses.txt", "holds 1 poses", "3 frames"});
  std::string poses;
  for (int k = 0; k < 3; ++k) poses += k == 1 ? "nan 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n" : "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n";
  testing::WriteFile(dir / "poses.txt", poses);
  Config cfg = TestConfig(dir.path());
  {
    FolderReader reader(cfg, Split::kTrain);
    EXPECT_EQ(reader.Sequence(0).num_frames, 2);
  }
  cfg.Set("data.bad_frame_policy", std::string("error"));
  ExpectErrorContaining([&] { FolderReader r(cfg, Split::kTrain); }, {"poses.txt entry 2", "NaN"});
  fs::remove(dir / "poses.txt");

  testing::WriteImage(dir / "sparse/frame0.png", cv::Mat(kH, kW + 2, CV_16UC1, cv::Scalar(5)));
  testing::WriteImage(dir / "gt/frame2.png", cv::Mat(kH, kW, CV_8UC1, cv::Scalar(5)));
  FolderReader reader(TestConfig(dir.path()), Split::kTrain);
  ExpectErrorContaining([&] { reader.LoadFrame(0, 0); }, {"sparse/frame0.png", "18x12"});
  ExpectErrorContaining([&] { reader.LoadFrame(0, 2); }, {"gt/frame2.png", "8-bit"});
  testing::WriteFile(dir / "K.txt", "14 0 7.5 0 15 5.5\n");
  ExpectErrorContaining([&] { FolderReader r(TestConfig(dir.path()), Split::kTrain); }, {"K.txt", "expected 9"});
}

// A frame whose rgb, sparse, gt or per-frame pose file is missing is skipped with a note naming the file
// (rgb/, sparse/ and gt/ all enumerate the frames, so a missing rgb is noticed too), or an error with
// data.bad_frame_policy=error.
TEST(FolderReader, FrameMissingAFileIsSkippedWithANoteNamingIt) {
  for (const std::string missing : {"rgb/frame2.png", "sparse/frame2.png", "gt/frame2.png", "poses/frame2.txt"}) {
    SCOPED_TRACE(missing);
    TempDir dir;
    WriteRecording(dir.path(), {0, 1, 2, 3, 4}, true);
    for (int i = 0; i < 5; ++i)
      testing::WritePoseFile(dir / "poses" / StrCat("frame", i, ".txt"), Pose(cv::Matx33d::eye(), cv::Vec3d(0, 0, i)));
    ASSERT_TRUE(fs::remove(dir / missing));
    Config cfg = TestConfig(dir.path());
    FolderReader reader(cfg, Split::kTrain);
    ASSERT_EQ(reader.Sequence(0).num_frames, 4);
    EXPECT_EQ(reader.LoadFrame(0, 2).frame_id, "frame3");
    EXPECT_DOUBLE_EQ(reader.LoadFrame(0, 2).cam_to_world.t()[2], 3.0);
    EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {": skipped 1 frame: ", missing, "does not exist"}))
        << testing::Join(reader.Notes());
    cfg.Set("data.bad_frame_policy", std::string("error"));
    ExpectErrorContaining([&] { FolderReader r(cfg, Split::kTrain); }, {missing, "does not exist", "bad_frame_policy"});
  }
}

// With a frame's rgb missing, poses.txt may hold a line for every stem or for the rgb files only: both pair
// the right poses with the frames that remain.
TEST(FolderReader, PosesTxtWithAMissingRgbFile) {
  TempDir dir;
  WriteRecording(dir.path(), {0, 1, 2, 3}, false);
  ASSERT_TRUE(fs::remove(dir / "rgb/frame2.png"));
  for (const std::vector<int> lines : {std::vector<int>{0, 1, 2, 3}, std::vector<int>{0, 1, 3}}) {
    std::string poses;
    for (int k : lines) poses += StrCat("1 0 0 0 0 1 0 0 0 0 1 ", k, " 0 0 0 1\n");
    testing::WriteFile(dir / "poses.txt", poses);
    FolderReader reader(TestConfig(dir.path()), Split::kTrain);
    ASSERT_EQ(reader.Sequence(0).num_frames, 3);
    EXPECT_EQ(reader.LoadFrame(0, 2).frame_id, "frame3");
    EXPECT_DOUBLE_EQ(reader.LoadFrame(0, 2).cam_to_world.t()[2], 3.0);
    EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {"rgb/frame2.png", "does not exist"})) << testing::Join(reader.Notes());
  }
  testing::WriteFile(dir / "poses.txt", "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n");
  ExpectErrorContaining([&] { FolderReader r(TestConfig(dir.path()), Split::kTrain); }, {"poses.txt", "holds 1 poses", "3 frames", "4 with"});
}

}  // namespace
}  // namespace rayfusion

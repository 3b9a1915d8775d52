#include "data/tum_reader.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <tuple>

#include "config/config_tree.h"
#include "core/config.h"
#include "support/reader_test_util.h"
#include "support/rgbd_benchmark_test_util.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::ExpectErrorContaining;
using testing::TempDir;
using testing::TumStamp;

// A K.txt for the 64x48 test images (the presets are for 640x480).
constexpr double kFx = 52.0, kFy = 51.5, kCx = 31.5, kCy = 23.5;

Config TestConfig(const fs::path& root, const fs::path& k_file) {
  Config cfg = testing::ReaderConfig("tum", root);
  if (!k_file.empty()) {
    testing::WriteFile(k_file, StrCat(kFx, " 0 ", kCx, "\n0 ", kFy, " ", kCy, "\n0 0 1\n"));
    cfg.Set("data.tum.k_file", k_file.string());
  }
  return cfg;
}

// The largest deviation of a pose from the expected one: rotation entries and translation in metres.
double PoseError(const Pose& a, const Pose& b) {
  return std::max(cv::norm(a.R() - b.R(), cv::NORM_INF), cv::norm(a.t() - b.t(), cv::NORM_INF));
}

TEST(TumReader, ReadsARecordingWithAssociationAndInterpolatedPoses) {
  TempDir dir;
  const fs::path seq = dir / "rgbd_dataset_freiburg1_test";
  const testing::TumTestRecording rec = testing::SimpleTumRecording(6);
  rec.Write(seq);
  const auto data = BuildDataset(TestConfig(seq, dir / "K.txt"), Split::kTrain);
  EXPECT_EQ(data->Name(), "tum");
  ASSERT_EQ(data->NumSequences(), 1);
  EXPECT_EQ(data->Sequence(0).id, "rgbd_dataset_freiburg1_test");
  ASSERT_EQ(data->Sequence(0).num_frames, 6);
  EXPECT_TRUE(data->Notes().empty()) << testing::Join(data->Notes());
  for (int i = 0; i < 6; ++i) {
    SCOPED_TRACE(i);
    const Frame f = data->LoadFrame(0, i);
    EXPECT_EQ(f.frame_id, TumStamp(rec.depth_times[i]));
    EXPECT_EQ(f.index, i);
    EXPECT_EQ(f.sequence_id, "rgbd_dataset_freiburg1_test");
    ASSERT_EQ(f.rgb.type(), CV_8UC3);
    EXPECT_EQ(f.rgb.size(), cv::Size(64, 48));
    EXPECT_EQ(f.rgb.at<cv::Vec3b>(3, 4), cv::Vec3b(200, 100, static_cast<uchar>(i))) << "colour frame i, RGB order";
    ASSERT_EQ(f.gt_depth_m.type(), CV_32FC1);
    EXPECT_EQ(f.gt_depth_m.size(), cv::Size(64, 48));
    EXPECT_EQ(f.gt_depth_m.at<float>(0, 0), 0.0f) << "0 stays invalid";
    EXPECT_NEAR(f.gt_depth_m.at<float>(5, 7), testing::TumTestDepthValue(i, 7, 5) / 5000.0, 1e-6);
    ASSERT_EQ(f.sparse_depth_m.type(), CV_32FC1);
    EXPECT_EQ(f.sparse_depth_m.size(), f.gt_depth_m.size());
    EXPECT_EQ(cv::countNonZero(f.sparse_depth_m), 0) << "TUM has no sparse input: the policy samples it";
    EXPECT_DOUBLE_EQ(f.K.fx_px, kFx);
    EXPECT_DOUBLE_EQ(f.K.fy_px, kFy);
    EXPECT_DOUBLE_EQ(f.K.cx_px, kCx);
    EXPECT_DOUBLE_EQ(f.K.cy_px, kCy);
    ASSERT_TRUE(f.has_pose);
    // Interpolated to the depth timestamp (between groundtruth entries 10 ms apart), not the colour's.
    const double t = testing::TumRounded(rec.depth_times[i]);
    EXPECT_LT(PoseError(f.cam_to_world, testing::TumTestPose(t)), 1e-6);
    EXPECT_GT(PoseError(f.cam_to_world, testing::TumTestPose(testing::TumRounded(rec.rgb_times[i]))), 1e-3);
  }
}

// associate.py's matching: closest pairs first, each colour frame used once, within max_time_diff_s.
TEST(TumReader, PairsDepthAndColourLikeAssociatePy) {
  TempDir dir;
  testing::TumTestRecording rec;
  rec.depth_times = {1000.000, 1000.100, 1000.112, 1000.200, 1000.300, 1000.310};
  rec.rgb_times = {999.990,   // 0: 10 ms from depth 0
                   1000.004,  // 1: 4 ms from depth 0: nearer, taken
                   1000.104,  // 2: 4 ms from depth 1, 8 ms from depth 2: goes to depth 1
                   1000.127,  // 3: 15 ms from depth 2: its partner, as colour 2 is taken
                   1000.231,  // 4: 31 ms from depth 3: too far, depth 3 has none
                   1000.306};  // 5: 4 ms from depth 5, 6 ms from depth 4: depth 4 is left without one
  for (double t = 999.95; t < 1000.36; t += 0.01) rec.gt_times.push_back(t);
  rec.Write(dir.path());
  Config cfg = TestConfig(dir.path(), dir / "K.txt");
  {
    const auto data = BuildDataset(cfg, Split::kTrain);
    ASSERT_EQ(data->Sequence(0).num_frames, 4);
    const std::vector<std::pair<int, int>> expected = {{0, 1}, {1, 2}, {2, 3}, {5, 5}};  // depth, colour
    for (int k = 0; k < 4; ++k) {
      const Frame f = data->LoadFrame(0, k);
      EXPECT_EQ(f.frame_id, TumStamp(rec.depth_times[expected[k].first])) << k;
      EXPECT_EQ(f.rgb.at<cv::Vec3b>(0, 0)[2], expected[k].second) << "depth " << expected[k].first;
    }
    EXPECT_TRUE(testing::HasNoteContaining(data->Notes(), {"skipped 2 frames", "depth/1000.200000.png (t=1000.200000)",
                                                           "no colour frame", "rgb.txt within 0.02 s", "0.031 s away"}))
        << testing::Join(data->Notes());
    EXPECT_TRUE(testing::HasNoteContaining(data->Notes(), {"depth/1000.300000.png", "went to the depth frame 1000.310000"}))
        << testing::Join(data->Notes());
  }
  cfg.Set("data.tum.max_time_diff_s", 0.05);
  {
    const auto data = BuildDataset(cfg, Split::kTrain);
    ASSERT_EQ(data->Sequence(0).num_frames, 5);  // depth 3 takes colour 4 (31 ms); depth 4 still has none
    EXPECT_EQ(data->LoadFrame(0, 3).rgb.at<cv::Vec3b>(0, 0)[2], 4);
  }
  cfg.Set("data.tum.max_time_diff_s", 0.02);
  cfg.Set("data.bad_frame_policy", std::string("error"));
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTrain); },
                        {"depth/1000.200000.png", "no colour frame", "bad_frame_policy"});
}

// Slerp, not a blend of matrices or quaternion components: groundtruth 90 ms apart while the camera turns
// 5 rad/s (0.45 rad between entries); a depth timestamp equal to an entry's takes that entry.
TEST(TumReader, InterpolatesRotationBySlerpBetweenSparseGroundTruth) {
  TempDir dir;
  testing::TumTestRecording rec;
  rec.rad_per_s = 5.0;
  for (int k = 0; k < 5; ++k) rec.gt_times.push_back(1000.0 + 0.09 * k);
  rec.depth_times = {1000.0123, 1000.045, 1000.09, 1000.1711, 1000.3591};
  rec.rgb_times = rec.depth_times;
  rec.Write(dir.path());
  const auto data = BuildDataset(TestConfig(dir.path(), dir / "K.txt"), Split::kTrain);
  ASSERT_EQ(data->Sequence(0).num_frames, 5);
  for (int i = 0; i < 5; ++i) {
    const Pose expected = testing::TumTestPose(testing::TumRounded(rec.depth_times[i]), 5.0);
    EXPECT_LT(PoseError(data->LoadFrame(0, i).cam_to_world, expected), 1e-6) << "depth frame " << i;
  }
}

TEST(TumReader, FramesWithoutGroundTruthAroundThemAreSkippedNamingTheLine) {
  TempDir dir;
  testing::TumTestRecording rec;
  for (int k = 0; k <= 20; ++k) rec.gt_times.push_back(1000.0 + 0.01 * k);  // [1000.00, 1000.20]
  for (int k = 0; k <= 10; ++k) rec.gt_times.push_back(1000.5 + 0.01 * k);  // a 0.3 s gap, then [1000.5, 1000.6]
  // before, inside, in the gap, inside, after, next to the NaN entry, next to the scaled entry
  rec.depth_times = {999.9, 1000.055, 1000.35, 1000.515, 1000.7, 1000.1333, 1000.1733};
  std::sort(rec.depth_times.begin(), rec.depth_times.end());
  rec.rgb_times = rec.depth_times;
  rec.Write(dir.path());
  // Three comment lines, then entry k on line k + 4: 1000.13 is line 17, 1000.17 line 21.
  std::string gt = testing::ReadAllBytes(dir / "groundtruth.txt");
  const auto replace_line = [&](const std::string& stamp, const std::string& line) {
    const size_t at = gt.find(stamp + " ");
    ASSERT_NE(at, std::string::npos) << stamp;
    gt.replace(at, gt.find('\n', at) - at, line);
  };
  replace_line("1000.130000", "1000.130000 nan 0 0 0 0 0 1");
  replace_line("1000.170000", "1000.170000 0 0 0 0 0 0 2");
  testing::WriteFile(dir / "groundtruth.txt", gt);
  Config cfg = TestConfig(dir.path(), dir / "K.txt");
  {
    const auto data = BuildDataset(cfg, Split::kTrain);
    ASSERT_EQ(data->Sequence(0).num_frames, 2);
    EXPECT_EQ(data->LoadFrame(0, 0).frame_id, "1000.055000");
    EXPECT_EQ(data->LoadFrame(0, 1).frame_id, "1000.515000");
    const std::vector<std::string> notes = data->Notes();
    EXPECT_TRUE(testing::HasNoteContaining(notes, {"skipped 5 frames", "depth/999.900000.png", "no groundtruth pose around it",
                                                   "covers 1000.000000 to 1000.600000", "groundtruth.txt:17: invalid pose",
                                                   "NaN", "and 2 more"}))
        << testing::Join(notes);
  }
  // The skip reasons one by one, in order, through data.bad_frame_policy=error on a frame range.
  cfg.Set("data.bad_frame_policy", std::string("error"));
  const std::vector<std::pair<int64_t, std::vector<std::string>>> cases = {
      {0, {"depth/999.900000.png", "no groundtruth pose around it"}},
      {2, {"depth/1000.133300.png", "groundtruth.txt:17: invalid pose", "NaN"}},
      {3, {"depth/1000.173300.png", "groundtruth.txt:21: invalid pose", "quaternion norm 2"}},
      {4, {"depth/1000.350000.png", "groundtruth.txt:24 and ", "groundtruth.txt:25)", "0.3 s apart", "max_pose_gap_s=0.1"}},
      {6, {"depth/1000.700000.png", "no groundtruth pose around it"}}};
  for (const auto& [frame, parts] : cases) {
    SCOPED_TRACE(frame);
    cfg.Set("data.train_frames", std::vector<int64_t>{frame, frame + 1});
    ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTrain); }, parts);
  }
  // A longer allowed gap interpolates across it.
  cfg.Set("data.bad_frame_policy", std::string("skip"));
  cfg.Set("data.train_frames", std::vector<int64_t>{0, 0});
  cfg.Set("data.tum.max_pose_gap_s", 0.5);
  EXPECT_EQ(BuildDataset(cfg, Split::kTrain)->Sequence(0).num_frames, 3);

  // No groundtruth.txt (the benchmark's secret sequences): every frame, has_pose = false, noted.
  fs::remove(dir / "groundtruth.txt");
  const auto data = BuildDataset(cfg, Split::kTrain);
  ASSERT_EQ(data->Sequence(0).num_frames, 7);
  EXPECT_FALSE(data->LoadFrame(0, 0).has_pose);
  EXPECT_TRUE(testing::HasNoteContaining(data->Notes(), {"no groundtruth.txt", "has_pose = false"})) << testing::Join(data->Notes());
}

TEST(TumReader, FolderOfSequencesSplitFilesFrameRangesAndCaps) {
  TempDir dir;
  testing::SimpleTumRecording(5).Write(dir / "seq_b");
  testing::SimpleTumRecording(3).Write(dir / "seq_a");
  fs::create_directories(dir / "calibration");  // no rgb.txt: not a sequence
  Config cfg = TestConfig(dir.path(), dir / "K.txt");
  {
    const auto data = BuildDataset(cfg, Split::kTrain);
    ASSERT_EQ(data->NumSequences(), 2);
    EXPECT_EQ(data->Sequence(0).id, "seq_a");
    EXPECT_EQ(data->Sequence(1).id, "seq_b");
    EXPECT_EQ(data->TotalFrames(), 8);
    EXPECT_TRUE(testing::HasNoteContaining(data->Notes(), {"split file", "data.train_split=train", "does not exist",
                                                           "using all 2 sequences"}))
        << testing::Join(data->Notes());
  }
  testing::WriteFile(dir / "tum_test.txt", "# held out\nseq_b\n");
  cfg.Set("data.test_split", std::string("tum_test.txt"));
  cfg.Set("data.test_frames", std::vector<int64_t>{1, 4});
  cfg.Set("data.frame_step", int64_t{2});
  {
    const auto data = BuildDataset(cfg, Split::kTest);
    ASSERT_EQ(data->NumSequences(), 1);
    EXPECT_EQ(data->Sequence(0).id, "seq_b");
    ASSERT_EQ(data->Sequence(0).num_frames, 2);  // candidates 1 and 3
    EXPECT_EQ(data->LoadFrame(0, 1).frame_id, TumStamp(testing::SimpleTumRecording(5).depth_times[3]));
  }
  cfg.Set("data.frame_step", int64_t{1});
  cfg.Set("data.max_sequences", int64_t{1});
  cfg.Set("data.train_split", std::string(""));
  EXPECT_EQ(BuildDataset(cfg, Split::kTrain)->NumSequences(), 1);
  testing::WriteFile(dir / "tum_test.txt", "seq_b\ncalibration\n");
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTest); }, {"tum_test.txt:2", "calibration", "rgb.txt does not exist"});

  // One sequence folder: the split is not used, data.<split>_frames splits it in time.
  Config one = TestConfig(dir / "seq_b", dir / "K.txt");
  one.Set("data.train_frames", std::vector<int64_t>{0, 3});
  one.Set("data.test_frames", std::vector<int64_t>{3, 0});
  EXPECT_EQ(BuildDataset(one, Split::kTrain)->Sequence(0).num_frames, 3);
  const auto test = BuildDataset(one, Split::kTest);
  ASSERT_EQ(test->Sequence(0).num_frames, 2);
  EXPECT_TRUE(test->Notes().empty()) << testing::Join(test->Notes());
}

// data.resize applies to this reader as to the others (BuildDataset wraps every reader).
TEST(TumReader, ResizeAppliesAtLoad) {
  TempDir dir;
  testing::SimpleTumRecording(2).Write(dir.path());
  Config cfg = TestConfig(dir.path(), dir / "K.txt");
  cfg.Set("data.resize.factor", 0.5);
  const auto data = BuildDataset(cfg, Split::kTrain);
  const Frame f = data->LoadFrame(0, 1);
  EXPECT_EQ(f.rgb.size(), cv::Size(32, 24));
  EXPECT_EQ(f.gt_depth_m.size(), cv::Size(32, 24));
  EXPECT_EQ(f.sparse_depth_m.size(), cv::Size(32, 24));
  EXPECT_DOUBLE_EQ(f.K.fx_px, kFx * 0.5);
  EXPECT_DOUBLE_EQ(f.K.cx_px, (kCx + 0.5) * 0.5 - 0.5);
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(3, 3), cv::Vec3b(200, 100, 1));
  // Nearest valid source depth in each 2x2 footprint: one of the four values, never a blend.
  const float d = f.gt_depth_m.at<float>(2, 3);
  bool is_source = false;
  for (int v = 4; v < 6; ++v)
    for (int u = 6; u < 8; ++u) is_source |= std::abs(d - testing::TumTestDepthValue(1, u, v) / 5000.0f) < 1e-6f;
  EXPECT_TRUE(is_source) << d;
  EXPECT_GT(f.gt_depth_m.at<float>(0, 0), 0.0f) << "the footprint of (0, 0) has valid pixels besides the invalid one";
  EXPECT_TRUE(f.has_pose);
}

TEST(TumReader, CameraPresetsAt640x480) {
  TempDir dir;
  const fs::path seq = dir / "rgbd_dataset_freiburg2_xyz";
  testing::SimpleTumRecording(2, cv::Size(640, 480)).Write(seq);
  Config cfg = TestConfig(seq, "");
  {
    const auto data = BuildDataset(cfg, Split::kTrain);
    const Frame f = data->LoadFrame(0, 0);
    EXPECT_EQ(f.rgb.size(), cv::Size(640, 480));
    EXPECT_DOUBLE_EQ(f.K.fx_px, 520.9);
    EXPECT_DOUBLE_EQ(f.K.fy_px, 521.0);
    EXPECT_DOUBLE_EQ(f.K.cx_px, 325.1);
    EXPECT_DOUBLE_EQ(f.K.cy_px, 249.7);
    EXPECT_TRUE(testing::HasNoteContaining(data->Notes(), {"intrinsics of fr2", "data.tum.camera=auto"}))
        << testing::Join(data->Notes());
  }
  const std::vector<std::pair<std::string, std::vector<double>>> presets = {
      {"fr1", {517.3, 516.5, 318.6, 255.3}}, {"fr3", {535.4, 539.2, 320.1, 247.6}}, {"ros", {525.0, 525.0, 319.5, 239.5}}};
  for (const auto& [camera, K] : presets) {
    cfg.Set("data.tum.camera", camera);
    const auto data = BuildDataset(cfg, Split::kTrain);
    const Frame f = data->LoadFrame(0, 1);
    EXPECT_DOUBLE_EQ(f.K.fx_px, K[0]) << camera;
    EXPECT_DOUBLE_EQ(f.K.fy_px, K[1]) << camera;
    EXPECT_DOUBLE_EQ(f.K.cx_px, K[2]) << camera;
    EXPECT_DOUBLE_EQ(f.K.cy_px, K[3]) << camera;
    EXPECT_TRUE(data->Notes().empty()) << testing::Join(data->Notes());
  }
  // A named camera and a K file together, and a folder whose name gives no camera, are errors.
  Config both = TestConfig(seq, dir / "K.txt");
  both.Set("data.tum.camera", std::string("fr1"));
  ExpectErrorContaining([&] { BuildDataset(both, Split::kTrain); }, {"data.tum.k_file", "data.tum.camera=fr1", "set one"});
  testing::SimpleTumRecording(2).Write(dir / "my_walk");
  ExpectErrorContaining([&] { BuildDataset(TestConfig(dir / "my_walk", ""), Split::kTrain); },
                        {"my_walk", "freiburg1", "data.tum.camera", "data.tum.k_file"});
  // A preset on images of another size: an error naming the file, not a silently wrong K.
  Config small = TestConfig(dir / "my_walk", "");
  small.Set("data.tum.camera", std::string("fr1"));
  ExpectErrorContaining([&] { BuildDataset(small, Split::kTrain); }, {"my_walk/depth/", "64x48", "640x480", "data.tum.k_file"});
}

TEST(TumReader, BadInputIsAnErrorNamingTheFileAndLine) {
  TempDir dir;
  ExpectErrorContaining([&] { BuildDataset(TestConfig(dir / "nowhere", dir / "K.txt"), Split::kTrain); },
                        {"nowhere", "does not exist"});
  ExpectErrorContaining([&] { BuildDataset(TestConfig(dir.path(), dir / "K.txt"), Split::kTrain); },
                        {"rgb.txt", "missing", "depth.txt"});
  const testing::TumTestRecording rec = testing::SimpleTumRecording(6);
  rec.Write(dir.path());
  const Config cfg = TestConfig(dir.path(), dir / "K.txt");
  const std::string rgb_txt = testing::ReadAllBytes(dir / "rgb.txt");
  const std::string depth_txt = testing::ReadAllBytes(dir / "depth.txt");
  const std::string gt_txt = testing::ReadAllBytes(dir / "groundtruth.txt");
  // Unparseable lines and timestamps out of order name the file and line (three comment lines first).
  const std::vector<std::tuple<std::string, std::string, std::vector<std::string>>> bad_lines = {
      {"depth.txt", depth_txt + "12x.5 depth/x.png\n", {"depth.txt:10", "'12x.5' is not a timestamp"}},
      {"rgb.txt", rgb_txt + "1001.0 rgb/a.png extra\n", {"rgb.txt:10", "not a 'timestamp filename' line"}},
      {"depth.txt", depth_txt + "1000.0 depth/early.png\n", {"depth.txt:10", "timestamp 1000.0", "time order"}},
      {"groundtruth.txt", gt_txt + "1001.0 1 2 3 0 0 0\n", {"groundtruth.txt:", "7 numbers", "timestamp tx ty tz qx qy qz qw"}},
      {"groundtruth.txt", gt_txt + "1001.0 1 2 3 0 0 0 one\n", {"groundtruth.txt:", "'one' is not a number"}}};
  for (const auto& [file, text, parts] : bad_lines) {
    SCOPED_TRACE(parts[0]);
    testing::WriteFile(dir / file, text);
    ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTrain); }, parts);
    testing::WriteFile(dir / file, file == "rgb.txt" ? rgb_txt : file == "depth.txt" ? depth_txt : gt_txt);
  }
  fs::rename(dir / "depth.txt", dir / "depth.bak");
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTrain); }, {"depth.txt", "does not exist"});
  fs::rename(dir / "depth.bak", dir / "depth.txt");
  // A frame missing its depth or colour file is skipped with a note naming it.
  const std::string depth1 = "depth/" + TumStamp(rec.depth_times[1]) + ".png";
  const std::string rgb2 = "rgb/" + TumStamp(rec.rgb_times[2]) + ".png";
  fs::rename(dir / depth1, dir / "d1.bak");
  fs::rename(dir / rgb2, dir / "c2.bak");
  {
    const auto data = BuildDataset(cfg, Split::kTrain);
    EXPECT_EQ(data->Sequence(0).num_frames, 4);
    EXPECT_TRUE(testing::HasNoteContaining(data->Notes(), {"skipped 2 frames", depth1, "depth image does not exist", rgb2,
                                                           "colour image of", "does not exist"}))
        << testing::Join(data->Notes());
  }
  fs::rename(dir / "d1.bak", dir / depth1);
  fs::rename(dir / "c2.bak", dir / rgb2);
  // Images of the wrong type or size, or cut short, are errors naming the file when the frame is read.
  const auto depth_of = [&](int i) { return dir / ("depth/" + TumStamp(rec.depth_times[i]) + ".png"); };
  testing::WriteImage(depth_of(1), cv::Mat(48, 64, CV_8UC1, cv::Scalar(9)));
  testing::WriteImage(depth_of(2), cv::Mat(48, 66, CV_16UC1, cv::Scalar(9)));
  testing::WriteImage(dir / ("rgb/" + TumStamp(rec.rgb_times[3]) + ".png"), cv::Mat(40, 64, CV_8UC3, cv::Scalar(1, 2, 3)));
  testing::TruncateFile(depth_of(4), 0.6);
  const auto data = BuildDataset(cfg, Split::kTrain);
  EXPECT_NO_THROW(data->LoadFrame(0, 0));
  ExpectErrorContaining([&] { data->LoadFrame(0, 1); }, {depth_of(1).string(), "8-bit"});
  ExpectErrorContaining([&] { data->LoadFrame(0, 2); }, {depth_of(2).string(), "66x48", "64x48"});
  ExpectErrorContaining([&] { data->LoadFrame(0, 3); }, {"rgb/" + TumStamp(rec.rgb_times[3]) + ".png", "64x40"});
  ExpectErrorContaining([&] { data->LoadFrame(0, 4); }, {depth_of(4).string(), "truncated"});
  ExpectErrorContaining([&] { data->LoadFrame(0, 9); }, {"out of range"});
  // A K file that is not a 3x3 matrix.
  testing::WriteFile(dir / "K.txt", "52 0 31.5 0 51.5 23.5\n");
  Config bad_k = DefaultConfig();
  bad_k.Set("data.name", std::string("tum"));
  bad_k.Set("data.root", dir.path().string());
  bad_k.Set("data.tum.k_file", (dir / "K.txt").string());
  ExpectErrorContaining([&] { BuildDataset(bad_k, Split::kTrain); }, {"K.txt", "expected 9"});
}

}  // namespace
}  // namespace rayfusion

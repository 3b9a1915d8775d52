#include "data/sevenscenes_reader.h"

#include <gtest/gtest.h>

#include "core/config.h"
#include "data/reader_io.h"
#include "support/reader_test_util.h"
#include "support/rgbd_benchmark_test_util.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::ExpectErrorContaining;
using testing::TempDir;

Config TestConfig(const fs::path& root) { return testing::ReaderConfig("sevenscenes", root); }

// chess: seq-01 (3 frames), seq-02 (2), seq-03 (2); train = sequences 1 and 3, test = sequence 2.
void WriteChess(const fs::path& scene) {
  testing::WriteSevenScenesSequence(scene, 1, 3);
  testing::WriteSevenScenesSequence(scene, 2, 2);
  testing::WriteSevenScenesSequence(scene, 3, 2);
  testing::WriteFile(scene / "TrainSplit.txt", "sequence1\nsequence3\n");
  testing::WriteFile(scene / "TestSplit.txt", "sequence2\n");
}

double PoseError(const Pose& a, const Pose& b) {
  return std::max(cv::norm(a.R() - b.R(), cv::NORM_INF), cv::norm(a.t() - b.t(), cv::NORM_INF));
}

TEST(SevenScenesReader, ReadsASceneWithItsSplitsAndFixedIntrinsics) {
  TempDir dir;
  WriteChess(dir / "chess");
  Config cfg = TestConfig(dir / "chess");
  const auto train = BuildDataset(cfg, Split::kTrain);
  EXPECT_EQ(train->Name(), "sevenscenes");
  ASSERT_EQ(train->NumSequences(), 2);
  EXPECT_EQ(train->Sequence(0).id, "chess/seq-01");
  EXPECT_EQ(train->Sequence(1).id, "chess/seq-03");
  EXPECT_EQ(train->Sequence(0).num_frames, 3);
  EXPECT_EQ(train->TotalFrames(), 5);
  EXPECT_TRUE(testing::HasNoteContaining(train->Notes(), {"not registered", "585"})) << testing::Join(train->Notes());
  for (int i = 0; i < 3; ++i) {
    SCOPED_TRACE(i);
    const Frame f = train->LoadFrame(0, i);
    EXPECT_EQ(f.sequence_id, "chess/seq-01");
    EXPECT_EQ(f.frame_id, testing::SevenScenesFrameName(i));
    EXPECT_EQ(f.index, i);
    ASSERT_EQ(f.rgb.type(), CV_8UC3);
    EXPECT_EQ(f.rgb.size(), cv::Size(640, 480));
    EXPECT_EQ(f.rgb.at<cv::Vec3b>(100, 200), cv::Vec3b(10, static_cast<uchar>(20 + i), 31)) << "RGB order";
    ASSERT_EQ(f.gt_depth_m.type(), CV_32FC1);
    EXPECT_EQ(f.gt_depth_m.size(), cv::Size(640, 480));
    EXPECT_EQ(f.gt_depth_m.at<float>(0, 0), 0.0f) << "65535 is invalid: 0";
    EXPECT_EQ(f.gt_depth_m.at<float>(0, 1), 0.0f);
    EXPECT_NEAR(f.gt_depth_m.at<float>(5, 7), testing::SevenScenesTestDepthMm(1, i, 7, 5) / 1000.0, 1e-6);
    EXPECT_EQ(cv::countNonZero(f.sparse_depth_m), 0) << "no sparse input: the policy samples it";
    EXPECT_EQ(f.sparse_depth_m.size(), f.gt_depth_m.size());
    EXPECT_DOUBLE_EQ(f.K.fx_px, 585.0);
    EXPECT_DOUBLE_EQ(f.K.fy_px, 585.0);
    EXPECT_DOUBLE_EQ(f.K.cx_px, 320.0);
    EXPECT_DOUBLE_EQ(f.K.cy_px, 240.0);
    EXPECT_TRUE(f.has_pose);
    EXPECT_LT(PoseError(f.cam_to_world, testing::SevenScenesTestPose(1, i)), 1e-6);
  }
  EXPECT_LT(PoseError(train->LoadFrame(1, 1).cam_to_world, testing::SevenScenesTestPose(3, 1)), 1e-6);

  const auto test = BuildDataset(cfg, Split::kTest);
  ASSERT_EQ(test->NumSequences(), 1);
  EXPECT_EQ(test->Sequence(0).id, "chess/seq-02");
  EXPECT_EQ(test->LoadFrame(0, 1).rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(10, 21, 32));

  // No validation split in 7-Scenes: an error naming the key (training then runs without validation).
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kVal); }, {"data.val_split='val'", "TrainSplit.txt", "TestSplit.txt"});
  // Empty: every sequence, noted; frame ranges and steps as in every reader.
  cfg.Set("data.train_split", std::string(""));
  cfg.Set("data.train_frames", std::vector<int64_t>{1, 0});
  const auto all = BuildDataset(cfg, Split::kTrain);
  ASSERT_EQ(all->NumSequences(), 3);
  EXPECT_EQ(all->TotalFrames(), 4);
  EXPECT_EQ(all->LoadFrame(0, 0).frame_id, "frame-000001");
  EXPECT_TRUE(testing::HasNoteContaining(all->Notes(), {"data.train_split is empty", "every seq-XX"})) << testing::Join(all->Notes());
}

TEST(SevenScenesReader, FolderOfScenesAndAMissingSplitFile) {
  TempDir dir;
  WriteChess(dir / "chess");
  testing::WriteSevenScenesSequence(dir / "fire", 1, 2);
  testing::WriteSevenScenesSequence(dir / "fire", 2, 1);
  testing::WriteFile(dir / "fire" / "TrainSplit.txt", "sequence1\n");  // no TestSplit.txt
  fs::create_directories(dir / "readme");                               // not a scene
  Config cfg = TestConfig(dir.path());
  const auto train = BuildDataset(cfg, Split::kTrain);
  ASSERT_EQ(train->NumSequences(), 3);
  EXPECT_EQ(train->Sequence(2).id, "fire/seq-01");
  const auto test = BuildDataset(cfg, Split::kTest);
  ASSERT_EQ(test->NumSequences(), 3);  // chess/seq-02, then every sequence of fire
  EXPECT_EQ(test->Sequence(0).id, "chess/seq-02");
  EXPECT_EQ(test->Sequence(1).id, "fire/seq-01");
  EXPECT_EQ(test->Sequence(2).id, "fire/seq-02");
  EXPECT_TRUE(testing::HasNoteContaining(test->Notes(), {"TestSplit.txt", "does not exist", "using all 2 sequences"}))
      << testing::Join(test->Notes());
  cfg.Set("data.max_sequences", int64_t{2});
  EXPECT_EQ(BuildDataset(cfg, Split::kTest)->NumSequences(), 2);
}

TEST(SevenScenesReader, SplitLinesAreCheckedNamingTheFileAndLine) {
  TempDir dir;
  WriteChess(dir.path());
  const Config cfg = TestConfig(dir.path());
  testing::WriteFile(dir / "TestSplit.txt", "seq-02\n");  // the folder's own name is accepted too
  EXPECT_EQ(BuildDataset(cfg, Split::kTest)->Sequence(0).id, FolderName(dir.path()) + "/seq-02");
  testing::WriteFile(dir / "TestSplit.txt", "sequence2\nsequenceX\n");
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTest); }, {"TestSplit.txt:2", "'sequenceX' is not a sequence name"});
  testing::WriteFile(dir / "TestSplit.txt", "# held out\nsequence9\n");
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTest); }, {"TestSplit.txt:2", "sequence9", "seq-09", "does not exist"});
  testing::WriteFile(dir / "TestSplit.txt", "\n");
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTest); }, {"TestSplit.txt", "lists no sequences"});
}

TEST(SevenScenesReader, ResizeAppliesAtLoad) {
  TempDir dir;
  WriteChess(dir.path());
  Config cfg = TestConfig(dir.path());
  cfg.Set("data.resize.factor", 0.1);
  const Frame f = BuildDataset(cfg, Split::kTrain)->LoadFrame(0, 2);
  EXPECT_EQ(f.rgb.size(), cv::Size(64, 48));
  EXPECT_EQ(f.gt_depth_m.size(), cv::Size(64, 48));
  EXPECT_DOUBLE_EQ(f.K.fx_px, 58.5);
  EXPECT_NEAR(f.K.cx_px, 320.5 * 0.1 - 0.5, 1e-12);
  EXPECT_NEAR(f.K.cy_px, 240.5 * 0.1 - 0.5, 1e-12);
  EXPECT_GT(f.gt_depth_m.at<float>(0, 0), 0.0f) << "the invalid pixels' footprint has valid depth";
  EXPECT_LT(f.gt_depth_m.at<float>(0, 0), 1.0f) << "65535 mm must not leak in as 65.5 m";
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(10, 10), cv::Vec3b(10, 22, 31));
}

TEST(SevenScenesReader, BadFramesAreSkippedOrErrorsNamingTheFile) {
  for (const std::string broken : {"frame-000001.depth.png", "frame-000001.color.png", "frame-000001.pose.txt"}) {
    SCOPED_TRACE(broken);
    TempDir dir;
    WriteChess(dir.path());
    ASSERT_TRUE(fs::remove(dir / "seq-01" / broken));
    Config cfg = TestConfig(dir.path());
    const auto data = BuildDataset(cfg, Split::kTrain);
    ASSERT_EQ(data->Sequence(0).num_frames, 2);
    EXPECT_EQ(data->LoadFrame(0, 1).frame_id, "frame-000002");
    EXPECT_TRUE(testing::HasNoteContaining(data->Notes(), {"seq-01: skipped 1 frame: ", broken, "does not exist"}))
        << testing::Join(data->Notes());
    cfg.Set("data.bad_frame_policy", std::string("error"));
    ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTrain); }, {broken, "does not exist", "bad_frame_policy"});
  }
  TempDir dir;
  WriteChess(dir.path());
  testing::WriteFile(dir / "seq-01/frame-000000.pose.txt", "nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  testing::WriteFile(dir / "seq-01/frame-000002.pose.txt", "2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n");
  Config cfg = TestConfig(dir.path());
  const auto data = BuildDataset(cfg, Split::kTrain);
  ASSERT_EQ(data->Sequence(0).num_frames, 1);
  EXPECT_EQ(data->LoadFrame(0, 0).frame_id, "frame-000001");
  EXPECT_TRUE(testing::HasNoteContaining(data->Notes(), {"skipped 2 frames", "frame-000000.pose.txt", "NaN",
                                                         "frame-000002.pose.txt", "not orthonormal"}))
      << testing::Join(data->Notes());
  cfg.Set("data.bad_frame_policy", std::string("error"));
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTrain); }, {"frame-000000.pose.txt", "NaN"});
}

TEST(SevenScenesReader, BadFilesAreErrorsNamingThem) {
  TempDir dir;
  ExpectErrorContaining([&] { BuildDataset(TestConfig(dir / "nowhere"), Split::kTrain); }, {"nowhere", "does not exist"});
  ExpectErrorContaining([&] { BuildDataset(TestConfig(dir.path()), Split::kTrain); }, {"no 7-Scenes scene", "seq-XX"});
  WriteChess(dir.path());
  const fs::path seq = dir / "seq-01";
  testing::WriteImage(seq / "frame-000001.depth.png", cv::Mat(480, 640, CV_8UC1, cv::Scalar(9)));
  testing::WriteImage(seq / "frame-000002.color.png", cv::Mat(240, 320, CV_8UC3, cv::Scalar(9, 9, 9)));
  const Config cfg = TestConfig(dir.path());
  {
    const auto data = BuildDataset(cfg, Split::kTrain);
    EXPECT_NO_THROW(data->LoadFrame(0, 0));
    ExpectErrorContaining([&] { data->LoadFrame(0, 1); }, {"frame-000001.depth.png", "8-bit"});
    ExpectErrorContaining([&] { data->LoadFrame(0, 2); }, {"frame-000002.color.png", "320x240", "640x480"});
    ExpectErrorContaining([&] { data->LoadFrame(0, 7); }, {"out of range"});
  }
  testing::TruncateFile(seq / "frame-000000.depth.png", 0.5);
  {
    const auto data = BuildDataset(cfg, Split::kTrain);
    ExpectErrorContaining([&] { data->LoadFrame(0, 0); }, {"frame-000000.depth.png", "truncated"});
  }
  // The first frame's size is checked when indexing: a recording of another size is not 7-Scenes' K.
  testing::WriteImage(seq / "frame-000000.depth.png", cv::Mat(48, 64, CV_16UC1, cv::Scalar(900)));
  ExpectErrorContaining([&] { BuildDataset(cfg, Split::kTrain); }, {"frame-000000.depth.png", "64x48", "640x480", "585"});
}

}  // namespace
}  // namespace rayfusion

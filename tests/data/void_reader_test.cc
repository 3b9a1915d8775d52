#include "data/void_reader.h"

#include <gtest/gtest.h>

#include <map>

#include "core/config.h"
#include "geometry/projection.h"
#include "support/reader_test_util.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::ExpectErrorContaining;
using testing::TempDir;

constexpr int kW = 20, kH = 12;
const char* const kColumns[] = {"image", "sparse_depth", "validity_map", "ground_truth", "absolute_pose", "intrinsics"};

// Writes void_<density> with the given (sequence, frame stem) lines in list order, for `split`.
void WriteVoid(const fs::path& root, int density, const std::string& split,
               const std::vector<std::pair<std::string, std::string>>& lines, bool three_by_four_poses = false) {
  const std::string variant = StrCat("void_", density);
  std::map<std::string, std::string> lists;
  int n = 0;
  for (const auto& [seq, stem] : lines) {
    const fs::path rel = fs::path(variant) / "data" / seq;
    const fs::path dir = root / rel;
    testing::WriteFile(dir / "K.txt", "18 0 9.5\n0 18 5.5\n0 0 1\n");
    testing::WriteImage(dir / "image" / (stem + ".png"), cv::Mat(kH, kW, CV_8UC3, cv::Scalar(0, 100, 200)));
    cv::Mat gt(kH, kW, CV_16UC1, cv::Scalar(256 * 2 + n));  // 2 m + n/256
    gt.at<uint16_t>(0, 0) = 0;
    testing::WriteImage(dir / "ground_truth" / (stem + ".png"), gt);
    // Sparse values everywhere; only the validity map decides which are samples.
    testing::WriteImage(dir / "sparse_depth" / (stem + ".png"), cv::Mat(kH, kW, CV_16UC1, cv::Scalar(256 * 3)));
    cv::Mat valid(kH, kW, CV_16UC1, cv::Scalar(0));
    valid.at<uint16_t>(2, 3) = 256;
    valid.at<uint16_t>(7, 11) = 256;
    testing::WriteImage(dir / "validity_map" / (stem + ".png"), valid);
    testing::WritePoseFile(dir / "absolute_pose" / (stem + ".txt"), testing::TestPose(0.02 * n, {0, 0, 0.05 * n}),
                           three_by_four_poses);
    const std::string paths[] = {(rel / "image" / (stem + ".png")).string(),
                                 (rel / "sparse_depth" / (stem + ".png")).string(),
                                 (rel / "validity_map" / (stem + ".png")).string(),
                                 (rel / "ground_truth" / (stem + ".png")).string(),
                                 (rel / "absolute_pose" / (stem + ".txt")).string(),
                                 (rel / "K.txt").string()};
    for (int c = 0; c < 6; ++c) lists[kColumns[c]] += paths[c] + "\n";
    ++n;
  }
  for (const auto& [column, text] : lists) testing::WriteFile(root / variant / StrCat(split, "_", column, ".txt"), text);
}

Config TestConfig(const fs::path& root, int64_t density = 150) {
  Config cfg = testing::ReaderConfig("void", root);
  cfg.Set("data.void.density", density);
  return cfg;
}

TEST(VoidReader, GroupsListLinesIntoSequencesInOrder) {
  TempDir dir;
  WriteVoid(dir.path(), 150, "train",
            {{"birthplace", "1552097915.5257"}, {"birthplace", "1552097915.6257"}, {"copyroom", "100"},
             {"birthplace", "1552097915.7257"}, {"copyroom", "101"}},
            /*three_by_four_poses=*/true);
  VoidReader reader(TestConfig(dir.path()), Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 2);
  EXPECT_EQ(reader.Sequence(0).id, "void_150/birthplace");
  EXPECT_EQ(reader.Sequence(0).num_frames, 3);
  EXPECT_EQ(reader.Sequence(1).id, "void_150/copyroom");
  EXPECT_EQ(reader.Sequence(1).num_frames, 2);
  EXPECT_EQ(reader.LoadFrame(0, 2).frame_id, "1552097915.7257");  // list order kept within a sequence
  const Frame f = reader.LoadFrame(1, 1);
  EXPECT_EQ(f.frame_id, "101");
  EXPECT_EQ(f.rgb.size(), cv::Size(kW, kH));
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(1, 1), cv::Vec3b(200, 100, 0));
  EXPECT_NEAR(f.gt_depth_m.at<float>(5, 5), 2.0 + 4 / 256.0, 1e-6);
  EXPECT_EQ(f.gt_depth_m.at<float>(0, 0), 0.0f);
  // The sparse depth is masked by the validity map.
  EXPECT_EQ(cv::countNonZero(f.sparse_depth_m), 2);
  EXPECT_FLOAT_EQ(f.sparse_depth_m.at<float>(7, 11), 3.0f);
  EXPECT_DOUBLE_EQ(f.K.fx_px, 18);
  EXPECT_NEAR(f.cam_to_world.t()[2], 0.2, 1e-9);
}

TEST(VoidReader, DensityAndSplitSelectTheLists) {
  TempDir dir;
  WriteVoid(dir.path(), 1500, "train", {{"a", "0"}, {"a", "1"}, {"a", "2"}});
  WriteVoid(dir.path(), 1500, "test", {{"b", "0"}});
  Config cfg = TestConfig(dir.path(), 1500);
  cfg.Set("data.test_split", std::string("test"));
  EXPECT_EQ(VoidReader(cfg, Split::kTrain).Sequence(0).id, "void_1500/a");
  EXPECT_EQ(VoidReader(cfg, Split::kTest).Sequence(0).id, "void_1500/b");
  cfg.Set("data.frame_step", int64_t{2});
  EXPECT_EQ(VoidReader(cfg, Split::kTrain).Sequence(0).num_frames, 2);
  // VOID has no val split: the default data.val_split ('val') is refused, naming the key.
  ExpectErrorContaining([&] { VoidReader r(cfg, Split::kVal); }, {"data.val_split", "'val'"});
  ExpectErrorContaining([&] { VoidReader r(TestConfig(dir.path(), 500), Split::kTrain); }, {"void_500", "does not exist"});
}

TEST(VoidReader, BadListsAndFilesNameTheFile) {
  TempDir dir;
  WriteVoid(dir.path(), 150, "train", {{"a", "0"}, {"a", "1"}, {"a", "2"}, {"a", "3"}});
  const Config cfg = TestConfig(dir.path());
  // A missing list file.
  ExpectErrorContaining([&] { VoidReader r(TestConfig(dir.path()), Split::kTest); }, {"test_image.txt", "does not exist"});
  // A line pointing nowhere skips its frame, with a note naming the file and the list line (an error with
  // data.bad_frame_policy=error).
  const fs::path list = dir / "void_150/train_ground_truth.txt";
  const std::string original = testing::ReadAllBytes(list);
  std::string edited = original;
  edited.replace(edited.find("ground_truth/2.png"), 18, "ground_truth/9.png");
  testing::WriteFile(list, edited);
  {
    VoidReader reader(cfg, Split::kTrain);
    EXPECT_EQ(reader.Sequence(0).num_frames, 3);
    EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {"skipped 1 frame", "ground_truth/9.png", "train_ground_truth.txt:3"}))
        << testing::Join(reader.Notes());
  }
  Config strict = cfg;
  strict.Set("data.bad_frame_policy", std::string("error"));
  ExpectErrorContaining([&] { VoidReader r(strict, Split::kTrain); }, {"ground_truth/9.png", "train_ground_truth.txt:3"});
  // Lists of different lengths.
  testing::WriteFile(list, original.substr(0, original.rfind('\n', original.size() - 2) + 1));
  ExpectErrorContaining([&] { VoidReader r(cfg, Split::kTrain); }, {"train_ground_truth.txt", "3 lines"});
  testing::WriteFile(list, original);

  // Bad poses are skipped (counted) or errors; bad images are errors at load time.
  testing::WriteFile(dir / "void_150/data/a/absolute_pose/1.txt", "1 0 0 nan\n0 1 0 0\n0 0 1 0\n");
  testing::WriteImage(dir / "void_150/data/a/ground_truth/2.png", cv::Mat(kH, kW + 1, CV_16UC1, cv::Scalar(3)));
  testing::WriteImage(dir / "void_150/data/a/sparse_depth/3.png", cv::Mat(kH, kW, CV_8UC1, cv::Scalar(3)));
  VoidReader reader(cfg, Split::kTrain);
  ASSERT_EQ(reader.Sequence(0).num_frames, 3);
  ASSERT_EQ(reader.Notes().size(), 1u);
  EXPECT_NE(reader.Notes()[0].find("skipped 1"), std::string::npos);
  ExpectErrorContaining([&] { reader.LoadFrame(0, 1); }, {"ground_truth/2.png", "21x12", "same size"});
  ExpectErrorContaining([&] { reader.LoadFrame(0, 2); }, {"sparse_depth/3.png", "8-bit"});
  testing::WriteFile(dir / "void_150/data/a/image/0.png", "garbage bytes, not a png");
  ExpectErrorContaining([&] { reader.LoadFrame(0, 0); }, {"image/0.png", "cannot decode"});
  ExpectErrorContaining([&] { VoidReader r(TestConfig(dir / "absent"), Split::kTrain); }, {"absent", "does not exist"});
}

TEST(VoidReader, FrameMissingAFileIsSkippedWithANoteNamingIt) {
  for (const std::string missing : {"ground_truth/2.png", "image/2.png", "absolute_pose/2.txt", "sparse_depth/2.png"}) {
    SCOPED_TRACE(missing);
    TempDir dir;
    WriteVoid(dir.path(), 150, "train", {{"a", "0"}, {"a", "1"}, {"a", "2"}, {"a", "3"}, {"a", "4"}});
    fs::remove(dir / "void_150/data/a" / missing);
    Config cfg = TestConfig(dir.path());
    VoidReader reader(cfg, Split::kTrain);
    ASSERT_EQ(reader.Sequence(0).num_frames, 4);
    EXPECT_EQ(reader.LoadFrame(0, 2).frame_id, "3");
    EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {"void_150/a: skipped 1 frame: ", missing, "does not exist"}))
        << testing::Join(reader.Notes());
    cfg.Set("data.bad_frame_policy", std::string("error"));
    ExpectErrorContaining([&] { VoidReader r(cfg, Split::kTrain); }, {missing, "does not exist", "bad_frame_policy"});
  }
}

TEST(VoidReader, RealSamples) {
  RAYFUSION_REQUIRE_SHARED_DATA();
  for (int64_t density : {150, 1500}) {
    SCOPED_TRACE(density);
    const Config cfg = TestConfig(testing::SharedDataDir() / "void", density);
    VoidReader reader(cfg, Split::kTrain);
    ASSERT_EQ(reader.NumSequences(), 1);
    EXPECT_EQ(reader.Sequence(0).id, StrCat("void_", density, "/hololens_000"));
    ASSERT_EQ(reader.Sequence(0).num_frames, 60);
    const Frame a = reader.LoadFrame(0, 0);
    const Frame b = reader.LoadFrame(0, 3);
    EXPECT_EQ(a.rgb.size(), cv::Size(540, 360));
    const int sparse = cv::countNonZero(a.sparse_depth_m > 0);
    EXPECT_GE(sparse, density * 0.9);
    EXPECT_LE(sparse, density);
    // Every sample lies on valid ground truth and agrees with it.
    cv::Mat diff;
    cv::absdiff(a.sparse_depth_m, a.gt_depth_m, diff);
    diff.setTo(0, a.sparse_depth_m == 0);
    double max_diff = 0;
    cv::minMaxLoc(diff, nullptr, &max_diff);
    EXPECT_LT(max_diff, 0.01);
    const ReprojectionStats s = ReprojectDepth(a.gt_depth_m, a.K, a.cam_to_world, b.gt_depth_m, b.K, b.cam_to_world);
    EXPECT_GT(s.num_compared, 10000);
    EXPECT_LT(s.median_relative_error, 0.01);
    std::printf("void_%lld frame 0 -> 3: GT median relative error %.4f, %d sparse points\n", static_cast<long long>(density),
                s.median_relative_error, sparse);
    // The sample ships train lists only: the test split is a clear error naming the missing list.
    Config test_cfg = cfg;
    test_cfg.Set("data.test_split", std::string("test"));
    ExpectErrorContaining([&] { VoidReader r(test_cfg, Split::kTest); }, {"test_image.txt", "does not exist"});
  }
}

}  // namespace
}  // namespace rayfusion

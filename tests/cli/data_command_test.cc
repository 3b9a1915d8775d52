// `rayfusion data` end to end: a user's folder recording written here, and the real ScanNet sample.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <string>
#include <vector>

#include "cli/command.h"
#include "support/cli_testing.h"
#include "support/rgbd_benchmark_test_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;

using testing::ContainsAll;
using testing::RunRayfusion;

// Three frames, 8x6, sparse in mm at two pixels, GT everywhere at 2 m except one invalid pixel, poses.
void WriteRecording(const fs::path& dir) {
  testing::WriteFile(dir / "K.txt", "8 0 3.5\n0 8 2.5\n0 0 1\n");
  std::string poses;
  for (int i = 0; i < 3; ++i) {
    fs::create_directories(dir / "rgb");
    fs::create_directories(dir / "sparse");
    fs::create_directories(dir / "gt");
    ASSERT_TRUE(cv::imwrite((dir / "rgb" / (std::to_string(i) + ".png")).string(), cv::Mat(6, 8, CV_8UC3, cv::Scalar(1, 2, 3))));
    cv::Mat sparse(6, 8, CV_16UC1, cv::Scalar(0));
    sparse.at<uint16_t>(1, 1) = 1500;
    sparse.at<uint16_t>(4, 6) = 2500;
    ASSERT_TRUE(cv::imwrite((dir / "sparse" / (std::to_string(i) + ".png")).string(), sparse));
    cv::Mat gt(6, 8, CV_16UC1, cv::Scalar(2000));
    gt.at<uint16_t>(0, 0) = 0;
    gt.at<uint16_t>(5, 7) = 3000;
    ASSERT_TRUE(cv::imwrite((dir / "gt" / (std::to_string(i) + ".png")).string(), gt));
    poses += "1 0 0 0 0 1 0 0 0 0 1 " + std::to_string(0.01 * i) + " 0 0 0 1\n";
  }
  testing::WriteFile(dir / "poses.txt", poses);
}

// `rayfusion ARGS`'s standard output; the test fails where it exits non-zero.
std::string OutputOf(const std::vector<std::string>& args) {
  const auto r = RunRayfusion(args);
  EXPECT_EQ(r.code, 0) << r.err;
  return r.out;
}

TEST(DataCommand, PrintsFramesAsText) {
  testing::TempDir dir;
  WriteRecording(dir.path());
  // The default policy (random_points, 300) takes all 47 valid GT pixels; the reader's own map has 2.
  const std::string out = OutputOf(
      {"data", "data.name=folder", "data.root=" + dir.path().string(), "data.folder.gt_scale=1000", "--limit", "2"});
  EXPECT_TRUE(ContainsAll(out, {"dataset folder",
                                "8x6 sparse=47 (policy random_points; dataset 2) gt_valid=97.9% gt=[2.000, 3.000] m",
                                "sparse input (data.sparse.*): random_points (300 valid GT pixels)",
                                "K=[fx 8.00 fy 8.00 cx 3.50 cy 2.50]",
                                "cam=(0.000, 0.000, 0.010) m",
                                "read 2 of 3 frames"}));
}

TEST(DataCommand, JsonIsOneDocument) {
  testing::TempDir dir;
  WriteRecording(dir.path());
  const auto r = RunRayfusion({"data", "data.name=folder", "data.root=" + dir.path().string(), "data.folder.gt_scale=1000",
                               "data.folder.sparse_scale=1000", "data.eval_sparse.policy=dataset", "--json", "--split", "test"});
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["dataset"], "folder");
  EXPECT_EQ(j["split"], "test");
  EXPECT_EQ(j["total_frames"], 3);
  ASSERT_EQ(j["frames"].size(), 3u);
  const auto& f1 = j["frames"][1];
  EXPECT_EQ(j["sparse_policy"], "dataset");  // the test split takes data.eval_sparse.*
  EXPECT_EQ(f1["sparse_points"], 2);
  EXPECT_EQ(f1["dataset_sparse_points"], 2);
  EXPECT_NEAR(f1["gt_min_m"].get<double>(), 2.0, 1e-6);
  EXPECT_NEAR(f1["gt_max_m"].get<double>(), 3.0, 1e-6);
  EXPECT_NEAR(f1["camera_position_m"][2].get<double>(), 0.01, 1e-9);
  EXPECT_TRUE(j["frames"][0]["reprojection_median_rel_error"].is_null());
  EXPECT_TRUE(f1["reprojection_median_rel_error"].is_number());
}

// ScanNet has no sparse input: the command shows what the configured policy gives the model (as training
// and evaluation sample it), next to the reader's own count (0), and the note of a frame left out.
TEST(DataCommand, ScanNetLayoutShowsThePolicysSparsePoints) {
  testing::TempDir dir;
  SyntheticOptions o = testing::TinySyntheticOptions(1, 1, 1, 4, 40, 30);
  o.num_objects = 1;
  GenerateSyntheticDataset(o, dir.path());
  const std::string scene = SyntheticSceneId(Split::kTrain, 0);
  ASSERT_TRUE(fs::remove(dir / "scans" / scene / "depth" / "2.png"));
  const std::vector<std::string> common = {"data", "data.name=scannet", "data.root=" + dir.path().string(),
                                           "data.train_split=scannetv2_train.txt", "data.test_split=scannetv2_test.txt"};
  std::vector<std::string> text_args = common;
  text_args.push_back("data.sparse.num_points=123");
  auto r = RunRayfusion(text_args);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(ContainsAll(r.out, {"3 frames", "sparse=123 (policy random_points; dataset 0)", "skipped 1 frame: ",
                                  "depth/2.png"}));
  EXPECT_EQ(r.out.find("sparse=0"), std::string::npos) << r.out;

  std::vector<std::string> json_args = common;
  for (const char* a : {"data.sparse.num_points=77", "--json"}) json_args.push_back(a);
  r = RunRayfusion(json_args);
  ASSERT_EQ(r.code, 0) << r.err;
  nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["sparse_policy"], "random_points");
  ASSERT_EQ(j["frames"].size(), 3u);
  for (const auto& f : j["frames"]) {
    EXPECT_EQ(f["sparse_points"], 77) << f.dump();
    EXPECT_EQ(f["dataset_sparse_points"], 0) << f.dump();
  }
  bool noted = false;
  for (const auto& n : j["notes"]) noted |= n.get<std::string>().find("depth/2.png") != std::string::npos;
  EXPECT_TRUE(noted) << j["notes"].dump();

  // The test split takes data.eval_sparse.* (its own num_points once it names a policy).
  json_args = common;
  for (const char* a : {"data.eval_sparse.policy=random_points", "data.eval_sparse.num_points=55", "--split", "test", "--json"})
    json_args.push_back(a);
  r = RunRayfusion(json_args);
  ASSERT_EQ(r.code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  ASSERT_FALSE(j["frames"].empty());
  EXPECT_EQ(j["frames"][0]["sparse_points"], 55);

  // data.bad_frame_policy=error: the missing depth is an error naming it.
  std::vector<std::string> strict_args = common;
  strict_args.push_back("data.bad_frame_policy=error");
  r = RunRayfusion(strict_args);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("depth/2.png"), std::string::npos) << r.err;
}

// The TUM RGB-D layout as the benchmark ships it (640x480, a freiburg1 folder: its intrinsics), read with
// nothing but data.name and data.root; poses interpolated to the depth timestamps.
TEST(DataCommand, PrintsATumRecording) {
  testing::TempDir dir;
  const fs::path seq = dir / "rgbd_dataset_freiburg1_desk";
  const testing::TumTestRecording rec = testing::SimpleTumRecording(4, cv::Size(640, 480));
  rec.Write(seq);
  const std::vector<std::string> common = {"data", "data.name=tum", "data.root=" + seq.string()};
  auto r = RunRayfusion(common);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(ContainsAll(r.out, {"dataset tum (data.root=", "sequence rgbd_dataset_freiburg1_desk: 4 frames"}));
  const std::string first = "rgbd_dataset_freiburg1_desk " + testing::TumStamp(rec.depth_times[0]) +
                            " [0] 640x480 sparse=300 (policy random_points; dataset 0) gt_valid=100.0% gt=[1.001, ";  // (0, 1): 5007
  EXPECT_TRUE(ContainsAll(r.out, {first, "K=[fx 517.30 fy 516.50 cx 318.60 cy 255.30]"}));
  const cv::Vec3d c = testing::TumTestPose(testing::TumRounded(rec.depth_times[2])).t();
  char cam[128];
  std::snprintf(cam, sizeof(cam), "cam=(%.3f, %.3f, %.3f) m", c[0], c[1], c[2]);
  EXPECT_TRUE(ContainsAll(r.out, {cam, "read 4 of 4 frames", "intrinsics of fr1 (data.tum.camera=auto"}));

  std::vector<std::string> json_args = common;
  json_args.push_back("--json");
  r = RunRayfusion(json_args);
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["dataset"], "tum");
  EXPECT_EQ(j["total_frames"], 4);
  ASSERT_EQ(j["frames"].size(), 4u);
  for (int i = 0; i < 4; ++i) {
    const auto& f = j["frames"][i];
    EXPECT_EQ(f["frame"], testing::TumStamp(rec.depth_times[i]));
    const cv::Vec3d t = testing::TumTestPose(testing::TumRounded(rec.depth_times[i])).t();
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(f["camera_position_m"][k].get<double>(), t[k], 1e-6) << i;
    EXPECT_NEAR(f["gt_max_m"].get<double>(), testing::TumTestDepthValue(i, 639, 479) / 5000.0, 1e-6);
  }

  // A depth frame whose colour frame is too far away is left out with a note naming it.
  testing::TumTestRecording late = rec;
  late.rgb_times[1] += 0.03;
  late.Write(seq);
  r = RunRayfusion(common);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(ContainsAll(r.out, {"3 frames",
                                  "depth/" + testing::TumStamp(rec.depth_times[1]) + ".png",
                                  "no colour frame"}));
}

TEST(DataCommand, PrintsASevenScenesScene) {
  testing::TempDir dir;
  testing::WriteSevenScenesSequence(dir / "office", 1, 2);
  testing::WriteFile(dir / "office" / "TrainSplit.txt", "sequence1\n");
  EXPECT_TRUE(ContainsAll(OutputOf({"data", "data.name=sevenscenes", "data.root=" + dir.path().string()}),
                          {"dataset sevenscenes",
                           "sequence office/seq-01: 2 frames",
                           "office/seq-01 frame-000001 [1] 640x480 sparse=300 (policy random_points; dataset 0)",
                           "K=[fx 585.00 fy 585.00 cx 320.00 cy 240.00]",
                           "cam=(0.100, 0.010, -0.020) m",
                           "not registered"}));
}

TEST(DataCommand, ErrorsNameTheProblem) {
  testing::TempDir dir;
  auto r = RunRayfusion({"data", "data.name=folder", "data.root=" + dir.path().string()});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("K.txt"), std::string::npos) << r.err;
  r = RunRayfusion({"data", "data.name=nope"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("known: "), std::string::npos) << r.err;
  // An unknown split is a usage error (exit code 2) naming the flag.
  r = RunRayfusion({"data", "--split", "dev"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--split"), std::string::npos) << r.err;
}

TEST(DataCommand, RealScanNetSample) {
  RAYFUSION_REQUIRE_SHARED_DATA();
  const auto r = RunRayfusion({"data", "data.name=scannet", "data.root=" + (testing::SharedDataDir() / "scannet").string(),
                               "data.frame_step=5", "--limit", "3", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["total_frames"], 40);
  ASSERT_EQ(j["frames"].size(), 3u);
  EXPECT_EQ(j["frames"][1]["frame"], "5");
  EXPECT_EQ(j["frames"][1]["width"], 540);
  EXPECT_LT(j["frames"][1]["reprojection_median_rel_error"].get<double>(), 0.02);
  ASSERT_FALSE(j["notes"].empty());  // no split file in the sample: all scenes, noted
}

}  // namespace
}  // namespace rayfusion

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <filesystem>

#include "cli/cli_testing.h"
#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/testing.h"
#include "data/synthetic_generator.h"
#include "train/trainer.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::RunRayfusion;

// A user's recording in the folder layout, made from synthetic frames: K.txt, rgb/, sparse/ (mm png),
// gt/, poses.txt (flattened 4x4 per line).
void WriteFolderRecording(const fs::path& synthetic_scene, const fs::path& out, int frames) {
  fs::create_directories(out / "rgb");
  fs::create_directories(out / "sparse");
  fs::create_directories(out / "gt");
  const auto K = Intrinsics::FromFile((synthetic_scene / "intrinsic" / "intrinsic_depth.txt").string());
  testing::WriteFile(out / "K.txt", StrCat(K.fx_px, " 0 ", K.cx_px, "\n0 ", K.fy_px, " ", K.cy_px, "\n0 0 1\n"));
  std::string poses;
  for (int i = 0; i < frames; ++i) {
    const std::string n = std::to_string(i);
    fs::copy_file(synthetic_scene / "color" / (n + ".jpg"), out / "rgb" / (n + ".jpg"));
    const cv::Mat depth_mm = cv::imread((synthetic_scene / "depth" / (n + ".png")).string(), cv::IMREAD_UNCHANGED);
    cv::imwrite((out / "gt" / (n + ".png")).string(), depth_mm);
    cv::Mat sparse = cv::Mat::zeros(depth_mm.size(), CV_16U);
    for (int y = 1; y < depth_mm.rows; y += 5)
      for (int x = 2; x < depth_mm.cols; x += 7) sparse.at<uint16_t>(y, x) = depth_mm.at<uint16_t>(y, x);
    cv::imwrite((out / "sparse" / (n + ".png")).string(), sparse);
    const auto pose = ReadNumbers(synthetic_scene / "pose" / (n + ".txt"), 16);
    for (double v : pose) poses += StrCat(v, " ");
    poses += "\n";
  }
  testing::WriteFile(out / "poses.txt", poses);
}

TEST(InferCommand, CompletesAFolderRecordingAndWritesScaledPngs) {
  testing::TempDir dir;
  SyntheticOptions o;
  o.num_train_sequences = 1;
  o.num_val_sequences = 0;
  o.num_test_sequences = 0;
  o.frames_per_sequence = 3;
  o.height_px = 32;
  o.width_px = 48;
  GenerateSyntheticDataset(o, dir / "synthetic");
  const Config cfg = Config::Load("", {"data.root=" + (dir / "synthetic").string(), "data.train_split=scannetv2_train.txt",
                                       "data.val_split=none.txt", "data.sparse.num_points=30", "data.clip.length=2",
                                       "train.batch_size=1", "train.max_steps=1", "train.val_every_steps=0",
                                       "model.spn.iterations=2", "model.depth_max_m=8", "system.log_level=warn"});
  Trainer(cfg, (dir / "run").string(), false).Run();
  WriteFolderRecording(dir / "synthetic" / "scans" / "synth_train_000", dir / "recording", 3);

  const auto r = RunRayfusion({"infer", "--checkpoint", (dir / "run" / "checkpoints" / "last.pt").string(), "--input",
                               (dir / "recording").string(), "--output", (dir / "out").string(), "infer.write_ply=true",
                               "system.log_level=warn"});
  ASSERT_EQ(r.code, 0) << r.err;
  for (int i = 0; i < 3; ++i) {
    const std::string n = std::to_string(i);
    const cv::Mat depth = cv::imread((dir / "out" / "depth" / (n + ".png")).string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(depth.type(), CV_16U) << n;
    EXPECT_EQ(depth.size(), cv::Size(48, 32));
    double lo, hi;
    cv::minMaxLoc(depth, &lo, &hi);
    EXPECT_GT(lo, 0.0) << "completed depth has holes";
    EXPECT_LE(hi / 256.0, 8.0 + 1e-3) << "depth beyond d_max at the x256 scale";
    EXPECT_TRUE(fs::exists(dir / "out" / "color" / (n + ".png")));
    EXPECT_TRUE(fs::exists(dir / "out" / "error" / (n + ".png")));
    EXPECT_TRUE(fs::exists(dir / "out" / "ply" / (n + ".ply")));
  }
  EXPECT_NE(r.out.find("scale_per_metre"), std::string::npos);

  // A recording without K.txt is refused: intrinsics are never guessed.
  fs::remove(dir / "recording" / "K.txt");
  const auto bad = RunRayfusion({"infer", "--checkpoint", (dir / "run" / "checkpoints" / "last.pt").string(), "--input",
                                 (dir / "recording").string(), "--output", (dir / "out2").string()});
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("K.txt"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace rayfusion

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "support/cli_testing.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::RunRayfusion;

TEST(InferCommand, CompletesAFolderRecordingAndWritesScaledPngs) {
  testing::TempDir dir;
  const auto run = testing::TrainTinyRun(dir.path());
  const std::string ckpt = run.checkpoint.string();

  const fs::path video = dir / "out" / "video" / "depth.mp4";
  const auto r = RunRayfusion({"infer", "--checkpoint", ckpt, "--input", run.recording.string(), "--output",
                               (dir / "out").string(), "infer.write_ply=true", "--video", video.string(),
                               "system.log_level=info"});
  ASSERT_EQ(r.code, 0) << r.err;
  // The progress line: frames done of the total, then done (3 fast frames: the first and the last line).
  const std::string log = r.out + r.err;  // wherever the logger's sink is
  EXPECT_NE(log.find("infer: 1/3 frames (33 %)"), std::string::npos) << log;
  EXPECT_NE(log.find("ETA"), std::string::npos) << log;
  EXPECT_NE(log.find("infer: 3/3 frames (100 %)"), std::string::npos) << log;
  // The video: one frame per input frame, RGB | sparse | completed depth side by side above a colour bar.
  {
    cv::VideoCapture capture(video.string());
    ASSERT_TRUE(capture.isOpened()) << video;
    int frames = 0;
    for (cv::Mat image; capture.read(image); ++frames) {
      EXPECT_EQ(image.cols, 3 * 48) << frames;
      EXPECT_GT(image.rows, 32) << frames;
    }
    EXPECT_EQ(frames, 3);
    const auto summary = nlohmann::json::parse(ReadTextFile(dir / "out" / "summary.json"));
    EXPECT_EQ(summary["video"]["frames"].get<int>(), 3);
    EXPECT_EQ(summary["video"]["color_range_m"].size(), 2u);
  }
  // A video path OpenCV cannot open (a folder) is an error naming it, before any frame runs.
  const auto bad_video = RunRayfusion({"infer", "--checkpoint", ckpt, "--input", run.recording.string(), "--output",
                                       (dir / "out3").string(), "--video", (dir / "out").string(), "system.log_level=warn"});
  EXPECT_EQ(bad_video.code, 1);
  EXPECT_NE(bad_video.err.find((dir / "out").string() + ": cannot open a video writer"), std::string::npos) << bad_video.err;
  EXPECT_FALSE(fs::exists(dir / "out3" / "depth")) << "no frame was completed";
  for (int i = 0; i < 3; ++i) {
    const std::string n = std::to_string(i);
    const cv::Mat depth = cv::imread((dir / "out" / "depth" / (n + ".png")).string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(depth.type(), CV_16U) << n;
    EXPECT_EQ(depth.size(), cv::Size(48, 32));
    double lo, hi;
    cv::minMaxLoc(depth, &lo, &hi);
    EXPECT_GT(lo, 0.0) << "completed depth has holes";
    EXPECT_LE(hi / 1000.0, 8.0 + 1e-3) << "depth beyond d_max at the default x1000 (mm) scale";
    EXPECT_TRUE(fs::exists(dir / "out" / "color" / (n + ".png")));
    EXPECT_TRUE(fs::exists(dir / "out" / "error" / (n + ".png")));
    EXPECT_TRUE(fs::exists(dir / "out" / "ply" / (n + ".ply")));
  }
  EXPECT_NE(r.out.find("scale_per_metre"), std::string::npos);

  // A recording whose third frame has another size is refused on that frame, naming it and both sizes.
  fs::copy(run.recording, dir / "mixed", fs::copy_options::recursive);
  testing::ResizeFolderFrame(dir / "mixed", "2", cv::Size(24, 16));
  const auto mixed = RunRayfusion({"infer", "--checkpoint", ckpt, "--input", (dir / "mixed").string(), "--output",
                                   (dir / "out_mixed").string(), "system.log_level=warn"});
  EXPECT_EQ(mixed.code, 1);
  EXPECT_NE(mixed.err.find("sequence 'mixed' frame 2 (id 2) is 24x16 but its frame 0 (id 0) is 48x32"),
            std::string::npos)
      << mixed.err;

  // A recording without K.txt is refused: intrinsics are never guessed.
  fs::remove(run.recording / "K.txt");
  const auto bad = RunRayfusion({"infer", "--checkpoint", ckpt, "--input",
                                 run.recording.string(), "--output", (dir / "out2").string()});
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("K.txt"), std::string::npos) << bad.err;
}

// A checkpoint that does not fit the configured model, and a cut-off one, are errors naming the file and
// (for the former) the differing keys and shapes.
TEST(InferCommand, CheckpointOfAnotherModelOrConfigAndTruncatedCheckpointAreRefused) {
  testing::TempDir dir;
  const auto run = testing::TrainTinyRun(dir.path());
  const std::string ckpt = run.checkpoint.string();
  auto infer = [&](const std::string& checkpoint, const std::string& override_key) {
    std::vector<std::string> args = {"infer", "--checkpoint", checkpoint, "--input", run.recording.string(), "--output",
                                     (dir / "out").string(), "system.log_level=warn"};
    if (!override_key.empty()) args.push_back(override_key);
    return RunRayfusion(args);
  };
  const auto channels = infer(ckpt, "model.cost_volume.out_channels=16");
  EXPECT_EQ(channels.code, 1);
  EXPECT_NE(channels.err.find(ckpt), std::string::npos) << channels.err;
  EXPECT_NE(channels.err.find("does not match this model"), std::string::npos) << channels.err;
  EXPECT_NE(channels.err.find("checkpoint [32"), std::string::npos) << "the stored shape: " << channels.err;
  EXPECT_NE(channels.err.find("model [16"), std::string::npos) << "the configured shape: " << channels.err;

  // Another registered variant: its extra or missing modules are listed by name.
  const auto variant = infer(ckpt, "model.name=rayfusion_no_fusion");
  EXPECT_EQ(variant.code, 1);
  EXPECT_NE(variant.err.find("fusion"), std::string::npos) << variant.err;
  EXPECT_NE(variant.err.find("differences"), std::string::npos) << variant.err;

  const fs::path cut = dir / "cut.pt";
  fs::copy_file(run.checkpoint, cut);
  fs::resize_file(cut, fs::file_size(cut) / 2);
  const auto truncated = infer(cut.string(), "");
  EXPECT_EQ(truncated.code, 1);
  EXPECT_NE(truncated.err.find(cut.string()), std::string::npos) << truncated.err;
  EXPECT_NE(truncated.err.find("truncated"), std::string::npos) << truncated.err;
}

}  // namespace
}  // namespace rayfusion

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <filesystem>

#include "support/cli_testing.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::RunRayfusion;

// `rayfusion export` of a checkpoint, then `rayfusion infer --torchscript` on a folder recording: the
// same pngs as `infer --checkpoint`, and frames of another size refused.
TEST(ExportCommand, ExportsACheckpointThatInferRunsLikeTheCheckpoint) {
  testing::TempDir dir;
  const auto run = testing::TrainTinyRun(dir.path());
  const std::string ckpt = run.checkpoint.string();
  const std::string model = (dir / "model.pt").string();

  const auto ex = RunRayfusion({"export", "--checkpoint", ckpt, "--height", "32", "--width", "48", "--output", model,
                                "system.log_level=warn"});
  ASSERT_EQ(ex.code, 0) << ex.err;
  EXPECT_TRUE(fs::exists(model));
  EXPECT_NE(ex.out.find("\"state_volume_shape\""), std::string::npos) << ex.out;
  EXPECT_NE(ex.out.find("\"units\": \"metres\""), std::string::npos) << ex.out;
  for (const auto& entry : fs::directory_iterator(dir.path()))
    EXPECT_EQ(entry.path().string().find(".tmp"), std::string::npos) << "temporary file left: " << entry.path();

  const auto ts = RunRayfusion({"infer", "--torchscript", model, "--input", run.recording.string(), "--output",
                                (dir / "out_ts").string(), "system.log_level=warn"});
  ASSERT_EQ(ts.code, 0) << ts.err;
  const auto eager = RunRayfusion({"infer", "--checkpoint", ckpt, "--input", run.recording.string(), "--output",
                                   (dir / "out_eager").string(), "system.log_level=warn"});
  ASSERT_EQ(eager.code, 0) << eager.err;
  for (int i = 0; i < 3; ++i) {
    const std::string png = "depth/" + std::to_string(i) + ".png";
    const cv::Mat a = cv::imread((dir / "out_ts" / png).string(), cv::IMREAD_UNCHANGED);
    const cv::Mat b = cv::imread((dir / "out_eager" / png).string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(a.type(), CV_16U) << png;
    ASSERT_EQ(a.size(), cv::Size(48, 32)) << png;
    double max_diff = 0;
    cv::Mat diff;
    cv::absdiff(a, b, diff);
    cv::minMaxLoc(diff, nullptr, &max_diff);
    EXPECT_LE(max_diff, 1.0) << png << ": TorchScript and eager depth differ by more than one png step";
    EXPECT_TRUE(fs::exists(dir / "out_ts" / "color" / (std::to_string(i) + ".png")));
    EXPECT_TRUE(fs::exists(dir / "out_ts" / "error" / (std::to_string(i) + ".png")));
  }
  EXPECT_TRUE(fs::exists(dir / "out_ts" / "summary.json"));

  // An export of another size is refused on the first frame, naming the file and both sizes.
  const std::string other = (dir / "model_40x48.pt").string();
  ASSERT_EQ(RunRayfusion({"export", "--checkpoint", ckpt, "--height", "40", "--width", "48", "--output", other,
                          "system.log_level=warn"})
                .code,
            0);
  const auto wrong = RunRayfusion({"infer", "--torchscript", other, "--input", run.recording.string(), "--output",
                                   (dir / "out_wrong").string(), "system.log_level=warn"});
  EXPECT_EQ(wrong.code, 1);
  EXPECT_NE(wrong.err.find("model_40x48.pt"), std::string::npos) << wrong.err;
  EXPECT_NE(wrong.err.find("40 x 48"), std::string::npos) << wrong.err;
  EXPECT_NE(wrong.err.find("32 x 48"), std::string::npos) << wrong.err;
}

TEST(ExportCommand, BadArgumentsAreErrorsNamingTheProblem) {
  testing::TempDir dir;
  auto run = [&](std::vector<std::string> args) {
    args.insert(args.begin(), "export");
    args.push_back("system.log_level=warn");
    return RunRayfusion(args);
  };
  const auto missing = run({"--checkpoint", (dir / "none.pt").string(), "--height", "32", "--width", "48", "--output",
                            (dir / "m.pt").string()});
  EXPECT_EQ(missing.code, 1);
  EXPECT_NE(missing.err.find("none.pt"), std::string::npos) << missing.err;

  testing::WriteFile(dir / "cut.pt", "PK\x03\x04 not a whole checkpoint");
  const auto truncated = run({"--checkpoint", (dir / "cut.pt").string(), "--height", "32", "--width", "48", "--output",
                              (dir / "m.pt").string()});
  EXPECT_EQ(truncated.code, 1);
  EXPECT_NE(truncated.err.find("cut.pt"), std::string::npos) << truncated.err;

  const auto zero = run({"--checkpoint", (dir / "cut.pt").string(), "--height", "0", "--width", "48", "--output",
                         (dir / "m.pt").string()});
  EXPECT_EQ(zero.code, 1);
  EXPECT_NE(zero.err.find("positive"), std::string::npos) << zero.err;

  // The output's folder cannot be created (a file stands where it should be).
  testing::WriteFile(dir / "file", "x");
  const auto unwritable = run({"--checkpoint", (dir / "cut.pt").string(), "--height", "32", "--width", "48",
                               "--output", (dir / "file" / "m.pt").string()});
  EXPECT_EQ(unwritable.code, 1);
  EXPECT_NE(unwritable.err.find((dir / "file").string()), std::string::npos) << unwritable.err;
  EXPECT_FALSE(fs::exists(dir / "m.pt"));

  // A missing required option is CLI11's usage error (its own non-zero code, not a user error's 1).
  const auto no_checkpoint = RunRayfusion({"export", "--height", "32", "--width", "48", "--output", (dir / "m.pt").string()});
  EXPECT_NE(no_checkpoint.code, 0);
  EXPECT_NE(no_checkpoint.code, 1);
  EXPECT_NE(no_checkpoint.err.find("--checkpoint"), std::string::npos) << no_checkpoint.err;
  const auto both = RunRayfusion({"infer", "--output", (dir / "o").string()});
  EXPECT_EQ(both.code, 1);
  EXPECT_NE(both.err.find("--torchscript"), std::string::npos) << both.err;
}

}  // namespace
}  // namespace rayfusion

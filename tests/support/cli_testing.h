// Runs the `rayfusion` CLI in-process for tests, capturing what it prints.
#pragma once

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "cli/command.h"
#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "data/synthetic_generator.h"
#include "geometry/intrinsics.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"
#include "train/trainer.h"

namespace rayfusion::testing {

struct CliResult {
  int code;
  std::string out;
  std::string err;
};

inline CliResult RunRayfusion(std::vector<std::string> args) {
  args.insert(args.begin(), "rayfusion");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  ::testing::internal::CaptureStdout();
  ::testing::internal::CaptureStderr();
  const int code = cli::RunCli(static_cast<int>(argv.size()), argv.data());
  CliResult r{code, ::testing::internal::GetCapturedStdout(), ::testing::internal::GetCapturedStderr()};
  return r;
}

// Success when `text` (what a command printed) contains every one of `parts`; else a failure naming those
// it lacks, then the text.
inline ::testing::AssertionResult ContainsAll(const std::string& text, const std::vector<std::string>& parts) {
  std::string missing;
  for (const std::string& p : parts)
    if (text.find(p) == std::string::npos) missing += "\n  '" + p + "'";
  if (missing.empty()) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "missing:" << missing << "\nin:\n" << text;
}

// A user's recording in the folder layout, made from synthetic frames: K.txt, rgb/, sparse/ (mm png),
// gt/, poses.txt (flattened 4x4 per line).
inline void WriteFolderRecording(const std::filesystem::path& synthetic_scene, const std::filesystem::path& out, int frames) {
  namespace fs = std::filesystem;
  fs::create_directories(out / "rgb");
  fs::create_directories(out / "sparse");
  fs::create_directories(out / "gt");
  const auto K = Intrinsics::FromFile((synthetic_scene / "intrinsic" / "intrinsic_depth.txt").string());
  WriteFile(out / "K.txt", StrCat(K.fx_px, " 0 ", K.cx_px, "\n0 ", K.fy_px, " ", K.cy_px, "\n0 0 1\n"));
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
  WriteFile(out / "poses.txt", poses);
}

// Replaces frame `stem` of a folder recording (rgb, sparse, gt) by a copy resized to `size`, so that the
// recording mixes frame sizes.
inline void ResizeFolderFrame(const std::filesystem::path& recording, const std::string& stem, cv::Size size) {
  const auto rgb = recording / "rgb" / (stem + ".jpg");
  cv::Mat image = cv::imread(rgb.string(), cv::IMREAD_COLOR);
  cv::resize(image, image, size, 0, 0, cv::INTER_AREA);
  cv::imwrite(rgb.string(), image);
  for (const char* folder : {"sparse", "gt"}) {
    const auto png = recording / folder / (stem + ".png");
    cv::Mat depth = cv::imread(png.string(), cv::IMREAD_UNCHANGED);
    cv::resize(depth, depth, size, 0, 0, cv::INTER_NEAREST);
    cv::imwrite(png.string(), depth);
  }
}

// What the infer / export tests run on: one synthetic 32 x 48 sequence of `frames` frames under
// <dir>/synthetic, a checkpoint after one training step on it, and the sequence as a folder recording.
struct TinyRun {
  std::filesystem::path checkpoint;  // <dir>/run/checkpoints/last.pt
  std::filesystem::path recording;   // <dir>/recording (folder layout, with gt/ and poses.txt)
};

inline TinyRun TrainTinyRun(const std::filesystem::path& dir, int frames = 3) {
  SyntheticOptions o = testing::TinySyntheticOptions(1, 0, 0, frames);
  GenerateSyntheticDataset(o, dir / "synthetic");
  const Config cfg = LoadConfig("", {"data.root=" + (dir / "synthetic").string(), "data.train_split=scannetv2_train.txt",
                                       "data.val_split=none.txt", "data.sparse.num_points=30", "data.clip.length=2",
                                       "train.batch_size=1", "train.max_steps=1", "train.val_every_steps=0",
                                       "model.spn.iterations=2", "model.depth_max_m=8", "system.log_level=warn"});
  Trainer(cfg, (dir / "run").string(), false).Run();
  WriteFolderRecording(dir / "synthetic" / "scans" / "synth_train_000", dir / "recording", frames);
  return {dir / "run" / "checkpoints" / "last.pt", dir / "recording"};
}

// The real `rayfusion` binary (RAYFUSION_BINARY_DIR/rayfusion, set by ctest; else build/rayfusion under the
// source folder), for tests that need separate processes.
inline std::string RayfusionBinary() {
  const char* dir = std::getenv("RAYFUSION_BINARY_DIR");
  return ((dir != nullptr ? std::filesystem::path(dir) : SourceDir() / "build") / "rayfusion").string();
}

}  // namespace rayfusion::testing

// The streaming API as a user program sees it: this test includes <rayfusion/depth_completer.h> only and
// links librayfusion.so (no internal header, no LibTorch). Its fixture (make_fixture.sh, a ctest fixture)
// is a 4-frame synthetic folder recording, a checkpoint trained one step on it (fusion ungated, so the
// carried state changes the second frame's depth) and its TorchScript exports.
#include <gtest/gtest.h>
#include <unistd.h>

#include <rayfusion/depth_completer.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;
using rayfusion::CompleterOptions;
using rayfusion::DepthCompleter;
using rayfusion::DepthFrame;
using rayfusion::DepthResult;

fs::path Fixture() {
  const char* dir = std::getenv("RAYFUSION_API_FIXTURE");
  return dir != nullptr ? fs::path(dir) : fs::path("build/tests/api/fixture");
}
std::string Checkpoint() { return (Fixture() / "run" / "checkpoints" / "last.pt").string(); }
std::string Export() { return (Fixture() / "export.pt").string(); }

cv::Mat ReadMetres(const fs::path& png) {
  cv::Mat mm = cv::imread(png.string(), cv::IMREAD_UNCHANGED), m;
  mm.convertTo(m, CV_32F, 1.0 / 1000.0);
  return m;
}

// Frame `i` of the fixture's recording, as a user reads it.
DepthFrame RecordingFrame(int i) {
  const fs::path root = Fixture() / "recording";
  DepthFrame f;
  f.color = cv::imread((root / "rgb" / (std::to_string(i) + ".png")).string(), cv::IMREAD_COLOR);
  f.sparse_depth_m = ReadMetres(root / "sparse" / (std::to_string(i) + ".png"));
  std::ifstream k_file(root / "K.txt");
  double k[9];
  for (double& v : k) k_file >> v;
  f.intrinsics = {k[0], k[4], k[2], k[5]};
  std::ifstream poses(root / "poses.txt");
  cv::Matx44d pose;
  for (int line = 0; line <= i; ++line)
    for (double& v : pose.val) poses >> v;
  f.cam_to_world = pose;
  return f;
}

double MaxAbsDiff(const cv::Mat& a, const cv::Mat& b) {
  EXPECT_EQ(a.size(), b.size());
  return cv::norm(a, b, cv::NORM_INF);
}

// Runs `fn`, expects rayfusion::Error, returns its message.
template <typename Fn>
std::string ErrorOf(Fn&& fn) {
  try {
    fn();
  } catch (const rayfusion::Error& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not a rayfusion::Error: " << e.what();
    return "";
  }
  ADD_FAILURE() << "no error";
  return "";
}

#define EXPECT_CONTAINS(text, part) EXPECT_NE(std::string(text).find(part), std::string::npos) << (text)

TEST(DepthCompleter, CompletesAVideoWithTheStateCarried) {
  DepthCompleter completer = DepthCompleter::Open(Checkpoint(), {"fp32", 1});
  EXPECT_EQ(completer.model_name(), "rayfusion");
  EXPECT_EQ(completer.precision(), "fp32");
  EXPECT_FALSE(completer.is_export());
  std::vector<DepthResult> results;
  for (int i = 0; i < 4; ++i) {
    const DepthResult r = completer.Complete(RecordingFrame(i));
    ASSERT_EQ(r.depth_m.type(), CV_32F);
    ASSERT_EQ(r.depth_m.size(), cv::Size(48, 32));
    ASSERT_EQ(r.confidence.type(), CV_32F);
    ASSERT_EQ(r.confidence.size(), cv::Size(48, 32));
    double lo, hi;
    cv::minMaxLoc(r.depth_m, &lo, &hi);
    EXPECT_GT(lo, 0.0) << i;
    EXPECT_LE(hi, 8.0 + 1e-4) << i << ": beyond model.depth_max_m";
    cv::minMaxLoc(r.confidence, &lo, &hi);
    EXPECT_GE(lo, 0.0);
    EXPECT_LE(hi, 1.0);
    EXPECT_EQ(r.fused, i > 0) << i;
    EXPECT_EQ(r.note, "") << i;
    EXPECT_GT(r.time_ms, 0.0);
    EXPECT_DOUBLE_EQ(r.intrinsics.fx_px, RecordingFrame(i).intrinsics.fx_px) << "no data.resize in this config";
    results.push_back(r);
  }
  // The state matters: frame 1 on its own (a fresh sequence) differs from frame 1 fused with frame 0.
  completer.Reset();
  const DepthResult alone = completer.Complete(RecordingFrame(1));
  EXPECT_FALSE(alone.fused);
  EXPECT_GT(MaxAbsDiff(alone.depth_m, results[1].depth_m), 1e-3);
  // After Reset the sequence replays exactly.
  completer.Reset();
  EXPECT_EQ(MaxAbsDiff(completer.Complete(RecordingFrame(0)).depth_m, results[0].depth_m), 0.0);
  EXPECT_EQ(MaxAbsDiff(completer.Complete(RecordingFrame(1)).depth_m, results[1].depth_m), 0.0);
}

TEST(DepthCompleter, TheExportGivesTheCheckpointsDepths) {
  DepthCompleter eager = DepthCompleter::Open(Checkpoint(), {"fp32", 1});
  DepthCompleter traced = DepthCompleter::Open(Export(), {"auto", 1});
  EXPECT_TRUE(traced.is_export());
  EXPECT_EQ(traced.precision(), "fp32");
  for (int i = 0; i < 4; ++i) {
    const DepthResult a = eager.Complete(RecordingFrame(i)), b = traced.Complete(RecordingFrame(i));
    EXPECT_EQ(a.fused, b.fused);
    EXPECT_LT(MaxAbsDiff(a.depth_m, b.depth_m), 1e-4) << "frame " << i;
    EXPECT_LT(MaxAbsDiff(a.confidence, b.confidence), 1e-4) << "frame " << i;
  }
}

TEST(DepthCompleter, SamplesAreTheSparseMapsPixels) {
  DepthCompleter from_map = DepthCompleter::Open(Checkpoint(), {"fp32", 1});
  DepthCompleter from_samples = DepthCompleter::Open(Checkpoint(), {"fp32", 1});
  for (int i = 0; i < 2; ++i) {
    DepthFrame f = RecordingFrame(i);
    DepthFrame s = f;
    s.sparse_depth_m = cv::Mat();
    for (int v = 0; v < f.sparse_depth_m.rows; ++v)
      for (int u = 0; u < f.sparse_depth_m.cols; ++u)
        if (const float d = f.sparse_depth_m.at<float>(v, u); d > 0) s.samples.push_back({u + 0.3, v - 0.4, d});
    ASSERT_GT(s.samples.size(), 10u);
    EXPECT_EQ(MaxAbsDiff(from_map.Complete(f).depth_m, from_samples.Complete(s).depth_m), 0.0) << i;
  }
}

TEST(DepthCompleter, AFrameWithoutPoseRunsSingleView) {
  DepthCompleter completer = DepthCompleter::Open(Checkpoint(), {"fp32", 1});
  completer.Complete(RecordingFrame(0));
  DepthFrame f = RecordingFrame(1);
  f.cam_to_world.reset();
  const DepthResult r = completer.Complete(f);
  EXPECT_FALSE(r.fused);
  EXPECT_CONTAINS(r.note, "missing pose");
  completer.Reset();
  EXPECT_EQ(MaxAbsDiff(r.depth_m, completer.Complete(RecordingFrame(1)).depth_m), 0.0) << "as a first frame";
}

TEST(DepthCompleter, AFrameOfAnotherSizeStartsANewSequence) {
  DepthCompleter completer = DepthCompleter::Open(Checkpoint(), {"fp32", 1});
  completer.Complete(RecordingFrame(0));
  DepthFrame small = RecordingFrame(1);
  cv::resize(small.color, small.color, cv::Size(24, 16), 0, 0, cv::INTER_AREA);
  cv::resize(small.sparse_depth_m, small.sparse_depth_m, cv::Size(24, 16), 0, 0, cv::INTER_NEAREST);
  small.intrinsics = {small.intrinsics.fx_px / 2, small.intrinsics.fy_px / 2, 11.5, 7.5};
  const DepthResult r = completer.Complete(small);
  EXPECT_EQ(r.depth_m.size(), cv::Size(24, 16));
  EXPECT_FALSE(r.fused);
  EXPECT_CONTAINS(r.note, "this frame is 24x16, the previous one 48x32: a new sequence starts");
  // The next frame of the new size fuses with it; one of the old size starts again.
  EXPECT_TRUE(completer.Complete(small).fused);
  const DepthResult back = completer.Complete(RecordingFrame(2));
  EXPECT_FALSE(back.fused);
  EXPECT_CONTAINS(back.note, "a new sequence starts");

  // An export runs its one size only: refused, naming both sizes.
  DepthCompleter traced = DepthCompleter::Open(Export());
  EXPECT_CONTAINS(ErrorOf([&] { traced.Complete(small); }),
                  "export.pt was exported for 48x32 frames, this frame is 24x16");
}

TEST(DepthCompleter, BadFramesAreRefusedNamingTheProblemAndKeepTheState) {
  DepthCompleter completer = DepthCompleter::Open(Checkpoint(), {"fp32", 1});
  const DepthResult first = completer.Complete(RecordingFrame(0));
  const DepthFrame good = RecordingFrame(1);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto bad = [&](auto&& edit) {
    DepthFrame f = good;  // with its own pixels: cv::Mat copies share them
    f.color = good.color.clone();
    f.sparse_depth_m = good.sparse_depth_m.clone();
    edit(f);
    return ErrorOf([&] { completer.Complete(f); });
  };
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.color = cv::Mat(); }), "DepthFrame::color is empty");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { cv::cvtColor(f.color, f.color, cv::COLOR_BGR2GRAY); }),
                  "DepthFrame::color must be CV_8UC3 (8-bit BGR), not CV_8UC1");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.sparse_depth_m = cv::Mat::zeros(16, 24, CV_32F); }),
                  "DepthFrame::sparse_depth_m is 24x16 but color is 48x32");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.sparse_depth_m.convertTo(f.sparse_depth_m, CV_16U, 1000); }),
                  "DepthFrame::sparse_depth_m must be CV_32F metres, not CV_16UC1");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.sparse_depth_m.at<float>(3, 5) = std::numeric_limits<float>::infinity(); }),
                  "DepthFrame::sparse_depth_m holds inf at (u 5, v 3)");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.sparse_depth_m.setTo(0); }), "DepthFrame has no sparse depth");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.samples.push_back({1, 1, 2.0}); }),
                  "give sparse_depth_m or samples, not both");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.sparse_depth_m = cv::Mat(); f.samples = {{10, 10, 2.0}, {48.6, 3, 2.0}}; }),
                  "DepthFrame::samples[1] at (u 48.6, v 3) px is outside the 48x32 image");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.sparse_depth_m = cv::Mat(); f.samples = {{10, 10, -1.0}}; }),
                  "DepthFrame::samples[0] has depth -1 m");
  EXPECT_CONTAINS(bad([&](DepthFrame& f) { f.intrinsics.cx_px = nan; }), "DepthFrame::intrinsics hold NaN or inf");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { f.intrinsics.fy_px = 0; }),
                  "focal lengths must be positive pixels, got fx_px");
  EXPECT_CONTAINS(bad([&](DepthFrame& f) { (*f.cam_to_world)(1, 3) = nan; }),
                  "DepthFrame::cam_to_world holds nan at row 1, column 3");
  EXPECT_CONTAINS(bad([](DepthFrame& f) { (*f.cam_to_world)(0, 0) *= 2; }), "DepthFrame::cam_to_world: invalid pose");
  // None of these touched the state: the good frame still fuses with frame 0, as without them.
  const DepthResult r = completer.Complete(good);
  EXPECT_TRUE(r.fused);
  DepthCompleter clean = DepthCompleter::Open(Checkpoint(), {"fp32", 1});
  EXPECT_EQ(MaxAbsDiff(clean.Complete(RecordingFrame(0)).depth_m, first.depth_m), 0.0);
  EXPECT_EQ(MaxAbsDiff(clean.Complete(good).depth_m, r.depth_m), 0.0);
}

TEST(DepthCompleter, BadFilesAndOptionsAreRefusedNamingThem) {
  const fs::path dir = fs::temp_directory_path() / ("rayfusion_api_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  EXPECT_CONTAINS(ErrorOf([&] { DepthCompleter::Open((dir / "none.pt").string()); }), "none.pt: no such file");
  EXPECT_CONTAINS(ErrorOf([&] { DepthCompleter::Open(dir.string()); }), ": not a file");
  std::ofstream(dir / "notes.pt") << "not a model\n";
  const std::string foreign = ErrorOf([&] { DepthCompleter::Open((dir / "notes.pt").string()); });
  EXPECT_CONTAINS(foreign, "notes.pt: neither a checkpoint of `rayfusion train`");
  EXPECT_CONTAINS(foreign, "nor a `rayfusion export` file");
  EXPECT_CONTAINS(ErrorOf([&] { DepthCompleter::Open((Fixture() / "export_batch2.pt").string()); }),
                  "export_batch2.pt was exported for batches of 2 frames; the streaming API runs one frame at a time");
  EXPECT_CONTAINS(ErrorOf([&] { DepthCompleter::Open(Export(), {"bf16"}); }), "a TorchScript export runs in fp32");
  EXPECT_CONTAINS(ErrorOf([&] { DepthCompleter::Open(Checkpoint(), {"fp16"}); }),
                  "CompleterOptions::precision must be fp32, bf16 or auto, not 'fp16'");
  EXPECT_CONTAINS(ErrorOf([&] { DepthCompleter::Open(Checkpoint(), {"fp32", -2}); }),
                  "CompleterOptions::threads must be >= 0");
  fs::remove_all(dir);
}

TEST(DepthCompleter, ErrorIsAStdRuntimeError) {
  try {
    DepthCompleter::Open("/nonexistent/model.pt");
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(dynamic_cast<const rayfusion::Error*>(&e), nullptr);
  }
}

}  // namespace

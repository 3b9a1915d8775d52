#include "eval/depth_video.h"

#include <gtest/gtest.h>

#include <opencv2/videoio.hpp>

#include <filesystem>
#include <stdexcept>

#include "core/error.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;

// A frame whose depth ramps from near_m (left) to near_m + 1 (right), with a few sparse samples.
struct TestFrame {
  cv::Mat rgb, sparse_m, depth_m;
};
TestFrame MakeFrame(cv::Size size, float near_m) {
  TestFrame f{cv::Mat(size, CV_8UC3, cv::Scalar(200, 50, 20)), cv::Mat::zeros(size, CV_32F), cv::Mat(size, CV_32F)};
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) f.depth_m.at<float>(y, x) = near_m + static_cast<float>(x) / size.width;
  for (int y = 2; y < size.height; y += 8)
    for (int x = 3; x < size.width; x += 9) f.sparse_m.at<float>(y, x) = f.depth_m.at<float>(y, x);
  return f;
}

TEST(DepthVideo, ComposedFrameIsRgbSparseAndDepthSideBySideAboveAColourBarWithEvenSides) {
  const TestFrame f = MakeFrame({47, 31}, 1.0f);
  const cv::Mat frame = ComposeDepthVideoFrame(f.rgb, f.sparse_m, f.depth_m, {1.0, 2.0});
  ASSERT_EQ(frame.type(), CV_8UC3);
  EXPECT_EQ(frame.cols, 3 * 47 + 1) << "padded to an even width";
  EXPECT_GT(frame.rows, 31) << "the colour bar below";
  EXPECT_EQ(frame.rows % 2, 0);
  // The RGB panel is the input (converted to BGR), below its label.
  EXPECT_EQ(frame.at<cv::Vec3b>(28, 20), cv::Vec3b(20, 50, 200));
  // Completed depth: near (left) is blue-ish, far (right) red-ish in turbo.
  const cv::Vec3b near = frame.at<cv::Vec3b>(28, 2 * 47 + 1), far = frame.at<cv::Vec3b>(28, 3 * 47 - 2);
  EXPECT_GT(near[0], near[2]);
  EXPECT_GT(far[2], far[0]);
  // Sparse panel: black where no sample, colour on a sample and its 3x3 neighbourhood.
  EXPECT_EQ(frame.at<cv::Vec3b>(28, 47 + 1), cv::Vec3b(0, 0, 0));
  EXPECT_NE(frame.at<cv::Vec3b>(26 + 1, 47 + 3 + 1), cv::Vec3b(0, 0, 0));
}

TEST(DepthVideo, WritesAnMp4ThatOpenCvReadsBackFrameByFrameWithTheFirstFramesRange) {
  testing::TempDir dir;
  const std::string path = (dir / "out.mp4").string();
  const cv::Size size(48, 32);
  VisualizationOptions vis;  // percentile range
  cv::Size video_size;
  {
    DepthVideoWriter video(path, size, 5.0, vis);
    video_size = video.video_size();
    for (int i = 0; i < 4; ++i) {
      const TestFrame f = MakeFrame(size, 1.0f + 2.0f * i);
      video.Add(f.rgb, f.sparse_m, f.depth_m);
    }
    // A later sequence of another size is resized to the video's.
    const TestFrame other = MakeFrame({24, 16}, 1.0f);
    video.Add(other.rgb, other.sparse_m, other.depth_m);
    EXPECT_EQ(video.frames(), 5);
    EXPECT_NEAR(video.range().min_m, 1.0 + 0.02, 0.05) << "the first frame's 2nd percentile, kept for every frame";
    EXPECT_NEAR(video.range().max_m, 2.0 - 0.02, 0.05);
  }
  cv::VideoCapture capture(path);
  ASSERT_TRUE(capture.isOpened()) << path;
  EXPECT_EQ(static_cast<int>(capture.get(cv::CAP_PROP_FRAME_WIDTH)), video_size.width);
  EXPECT_EQ(static_cast<int>(capture.get(cv::CAP_PROP_FRAME_HEIGHT)), video_size.height);
  int frames = 0;
  for (cv::Mat image; capture.read(image); ++frames) EXPECT_EQ(image.size(), video_size) << frames;
  EXPECT_EQ(frames, 5);

  // Fixed range: the configured one, whatever the depth.
  vis.color_range = "fixed";
  vis.color_min_m = 0.5;
  vis.color_max_m = 4.0;
  DepthVideoWriter fixed((dir / "fixed.mp4").string(), size, 5.0, vis);
  const TestFrame f = MakeFrame(size, 7.0f);
  fixed.Add(f.rgb, f.sparse_m, f.depth_m);
  EXPECT_DOUBLE_EQ(fixed.range().min_m, 0.5);
  EXPECT_DOUBLE_EQ(fixed.range().max_m, 4.0);
}

TEST(DepthVideo, AWriterThatCannotBeOpenedIsAnErrorNamingThePath) {
  testing::TempDir dir;
  const std::string path = dir.path().string();  // a folder, not a file
  const std::string err = testing::ErrorMessageOf([&] { DepthVideoWriter(path, {48, 32}, 10.0, VisualizationOptions{}); });
  EXPECT_NE(err.find(path + ": cannot open a video writer"), std::string::npos) << err;
}

TEST(DepthVideo, TheVideoAppearsOnlyWhenFinishedAndAnErrorOnTheWayLeavesNoFile) {
  testing::TempDir dir;
  const fs::path path = dir / "video.mp4";
  const TestFrame f = MakeFrame({48, 32}, 1.0f);
  try {
    DepthVideoWriter video(path.string(), {48, 32}, 5.0, VisualizationOptions{});
    video.Add(f.rgb, f.sparse_m, f.depth_m);
    throw std::runtime_error("the run failed");
  } catch (const std::runtime_error&) {
  }
  EXPECT_TRUE(fs::is_empty(dir.path())) << "a partial video or its temporary file was left";
  DepthVideoWriter video(path.string(), {48, 32}, 5.0, VisualizationOptions{});
  video.Add(f.rgb, f.sparse_m, f.depth_m);
  EXPECT_FALSE(fs::exists(path)) << "the unfinished video is already under its name";
  video.Close();
  EXPECT_TRUE(fs::is_regular_file(path));
  int files = 0;
  for (const auto& entry : fs::directory_iterator(dir.path())) files += entry.is_regular_file() ? 1 : 0;
  EXPECT_EQ(files, 1);
}

TEST(FrameProgress, ReportsTheFirstFrameThenAtMostOncePerIntervalAndAlwaysTheLastWithAnEta) {
  FrameProgress progress(10, 1.0);
  EXPECT_EQ(progress.TickAt(0.4), "1/10 frames (10 %), 0.40 s/frame, ETA 4s");
  EXPECT_EQ(progress.TickAt(0.9), "") << "within a second of the last line";
  EXPECT_EQ(progress.TickAt(1.2), "");
  EXPECT_EQ(progress.TickAt(1.6), "4/10 frames (40 %), 0.40 s/frame, ETA 2s");
  for (int i = 5; i < 10; ++i) progress.TickAt(1.7);
  EXPECT_EQ(progress.TickAt(2.0), "10/10 frames (100 %), 0.20 s/frame, done in 2s") << "the last frame always";
  EXPECT_EQ(FormatDurationS(158), "2m38s");
  EXPECT_EQ(FormatDurationS(4000), "1h06m");
}

}  // namespace
}  // namespace rayfusion

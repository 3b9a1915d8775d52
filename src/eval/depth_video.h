// `rayfusion infer --video`: a recording's completed depth as one video, each frame RGB | sparse input |
// completed depth side by side, both depths colour-mapped (turbo, black = no value) with ONE range for the
// whole video so that a colour means the same depth in every frame, and a colour bar with that range in
// metres below. Written with OpenCV's cv::VideoWriter (MPEG-4 part 2, fourcc mp4v). Also the progress line
// of a frame loop (frames done / total, time per frame, ETA).
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/videoio.hpp>

#include <chrono>
#include <memory>
#include <string>

#include "core/atomic_file.h"
#include "core/non_copyable.h"
#include "eval/depth_visualization.h"

namespace rayfusion {

// One video frame (BGR8): rgb (CV_8UC3, RGB order), sparse_m and depth_m (CV_32F metres) of one size side
// by side, labelled, above a colour bar of `range`. Sparse samples are drawn as 3x3 squares to be visible.
// Its width and height are even (a column / row of black is added where needed: encoders want that).
cv::Mat ComposeDepthVideoFrame(const cv::Mat& rgb, const cv::Mat& sparse_m, const cv::Mat& depth_m, const ColorRange& range);

class DepthVideoWriter : NonCopyable {
 public:
  // Opens `path` for frames of `frame_size` (the size of the recording's frames, e.g. 512 x 384) at `fps`.
  // The colour range: infer.color_range=fixed -> [infer.color_min_m, infer.color_max_m]; percentile (the
  // default) -> the percentiles of the FIRST frame's completed depth, then kept for the whole video.
  // Throws naming the path when OpenCV cannot open a writer for it (no folder, no mp4v encoder, ...).
  DepthVideoWriter(const std::string& path, cv::Size frame_size, double fps, const VisualizationOptions& vis);
  ~DepthVideoWriter();

  // Appends one frame; inputs of another size than `frame_size` (a later sequence) are resized to it.
  void Add(const cv::Mat& rgb, const cv::Mat& sparse_m, const cv::Mat& depth_m);
  // Finishes the video and renames it over the path (until then it is a hidden temporary file beside it).
  // Also done by the destructor, except while an exception unwinds: then the partial video is removed.
  void Close();

  int64_t frames() const { return frames_; }
  cv::Size video_size() const { return video_size_; }  // of the composed frames
  const ColorRange& range() const { return range_; }
  const std::string& range_source() const { return range_source_; }  // how the range was chosen, for summaries

 private:
  std::string path_;
  cv::Size frame_size_, video_size_;
  VisualizationOptions vis_;
  ColorRange range_;
  std::string range_source_;
  bool range_set_ = false;
  std::unique_ptr<PendingFile> file_;
  int uncaught_at_open_ = 0;
  cv::VideoWriter writer_;
  int64_t frames_ = 0;
};

// The progress of a loop over `total` frames: Tick() after each frame returns a line such as
// "12/200 frames (6 %), 0.84 s/frame, ETA 2m38s" when one is due (the first frame, then at most one per
// `min_interval_s`, and always the last frame), else "".
class FrameProgress {
 public:
  explicit FrameProgress(int64_t total, double min_interval_s = 1.0);
  std::string Tick();
  // The same with the time since the start given (seconds), for tests.
  std::string TickAt(double elapsed_s);

 private:
  int64_t total_, done_ = 0;
  double min_interval_s_, last_report_s_ = -1.0;
  std::chrono::steady_clock::time_point start_;
};

// 158 -> "2m38s", 4000 -> "1h06m", 7.2 -> "7s".
std::string FormatDurationS(double seconds);

}  // namespace rayfusion

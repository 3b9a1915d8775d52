#include "eval/depth_video.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>

#include <spdlog/spdlog.h>

#include "core/error.h"

namespace rayfusion {

namespace {

void Label(cv::Mat& panel, const std::string& text) {
  // Readable from a 160 px wide panel up: the text scales with the panel.
  const double scale = std::clamp(panel.cols / 600.0, 0.3, 0.9);
  const int thickness = scale > 0.6 ? 2 : 1;
  int baseline = 0;
  const cv::Size size = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, thickness, &baseline);
  cv::rectangle(panel, {0, 0, std::min(size.width + 8, panel.cols), std::min(size.height + baseline + 6, panel.rows)},
                cv::Scalar(0, 0, 0), cv::FILLED);
  cv::putText(panel, text, {4, size.height + 3}, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255), thickness,
              cv::LINE_AA);
}

// A horizontal turbo bar of `width` with the range's ends written in metres.
cv::Mat ColorBar(int width, const ColorRange& range) {
  const int height = std::clamp(width / 24, 16, 40);
  cv::Mat ramp(1, width, CV_32F);
  for (int x = 0; x < width; ++x)
    ramp.at<float>(0, x) = static_cast<float>(range.min_m + (range.max_m - range.min_m) * (x + 0.5) / width);
  cv::Mat bar;
  cv::resize(ColorizeDepth(ramp, range), bar, {width, height}, 0, 0, cv::INTER_NEAREST);
  const double scale = std::clamp(height / 40.0, 0.3, 0.8);
  // White on a black outline reads on every colour of the map.
  auto text = [&](const std::string& t, bool right) {
    int baseline = 0;
    const int w = cv::getTextSize(t, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline).width;
    const cv::Point at(right ? width - w - 4 : 4, height - height / 4);
    cv::putText(bar, t, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
    cv::putText(bar, t, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  };
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.2f m", range.min_m);
  text(buf, false);
  std::snprintf(buf, sizeof(buf), "%.2f m", range.max_m);
  text(buf, true);
  return bar;
}

}  // namespace

cv::Mat ComposeDepthVideoFrame(const cv::Mat& rgb, const cv::Mat& sparse_m, const cv::Mat& depth_m, const ColorRange& range) {
  RAYFUSION_CHECK(rgb.type() == CV_8UC3 && sparse_m.type() == CV_32F && depth_m.type() == CV_32F &&
                      rgb.size() == sparse_m.size() && rgb.size() == depth_m.size(),
                  "ComposeDepthVideoFrame: need CV_8UC3 RGB and CV_32F sparse / completed depth of one size");
  cv::Mat rgb_panel;
  cv::cvtColor(rgb, rgb_panel, cv::COLOR_RGB2BGR);
  // A single pixel is invisible in a video: each sample becomes a 3x3 square (the larger depth wins).
  cv::Mat grown;
  cv::dilate(sparse_m, grown, cv::Mat::ones(3, 3, CV_8U));
  cv::Mat sparse_panel = ColorizeDepth(grown, range);
  cv::Mat depth_panel = ColorizeDepth(depth_m, range);
  Label(rgb_panel, "RGB");
  Label(sparse_panel, "sparse input (" + std::to_string(cv::countNonZero(sparse_m > 0)) + " points)");
  Label(depth_panel, "completed depth");
  cv::Mat row, frame;
  cv::hconcat(std::vector<cv::Mat>{rgb_panel, sparse_panel, depth_panel}, row);
  cv::vconcat(row, ColorBar(row.cols, range), frame);
  if (frame.cols % 2 != 0 || frame.rows % 2 != 0)
    cv::copyMakeBorder(frame, frame, 0, frame.rows % 2, 0, frame.cols % 2, cv::BORDER_CONSTANT, cv::Scalar(0, 0, 0));
  return frame;
}

DepthVideoWriter::DepthVideoWriter(const std::string& path, cv::Size frame_size, double fps, const VisualizationOptions& vis)
    : path_(path), frame_size_(frame_size), vis_(vis) {
  RAYFUSION_CHECK(fps > 0, path, ": video frame rate must be positive, got ", fps);
  RAYFUSION_CHECK(frame_size.width > 0 && frame_size.height > 0, path, ": video of empty frames");
  const cv::Mat blank = cv::Mat::zeros(frame_size, CV_32F);
  video_size_ = ComposeDepthVideoFrame(cv::Mat::zeros(frame_size, CV_8UC3), blank, blank, {0.0, 1.0}).size();
  RAYFUSION_CHECK(!std::filesystem::is_directory(path), path, ": cannot open a video writer: the path is a folder, not a .mp4 file");
  // OpenCV writes a temporary file beside the target (same extension, so the same container), renamed over
  // `path` when the video is finished: a run that dies on the way leaves no truncated video under that name.
  file_ = std::make_unique<PendingFile>(path);
  uncaught_at_open_ = std::uncaught_exceptions();
  writer_.open(file_->temp_path().string(), cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps, video_size_, true);
  RAYFUSION_CHECK(writer_.isOpened(), path, ": cannot open a video writer (OpenCV VideoWriter, fourcc mp4v, ", video_size_.width,
                  "x", video_size_.height, "): is the folder writable, the name a .mp4 file, and OpenCV built with FFmpeg?");
  if (vis.color_range == "fixed") {
    range_ = {vis.color_min_m, vis.color_max_m};
    range_source_ = "fixed: infer.color_min_m .. infer.color_max_m";
    range_set_ = true;
  }
}

DepthVideoWriter::~DepthVideoWriter() {
  if (std::uncaught_exceptions() > uncaught_at_open_) {
    // Unwinding from an error: the partial video is dropped (file_ removes its temporary file).
    writer_.release();
    return;
  }
  try {
    Close();
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
  }
}

void DepthVideoWriter::Add(const cv::Mat& rgb, const cv::Mat& sparse_m, const cv::Mat& depth_m) {
  RAYFUSION_CHECK(writer_.isOpened(), path_, ": frame added after the video was closed");
  cv::Mat r = rgb, s = sparse_m, d = depth_m;
  if (rgb.size() != frame_size_) {
    cv::resize(rgb, r, frame_size_, 0, 0, cv::INTER_AREA);
    cv::resize(sparse_m, s, frame_size_, 0, 0, cv::INTER_NEAREST);
    cv::resize(depth_m, d, frame_size_, 0, 0, cv::INTER_NEAREST);
  }
  if (!range_set_) {
    range_ = vis_.RangeFor(d);
    range_source_ = "percentiles infer.color_percentile_low / _high of the first frame's completed depth";
    range_set_ = true;
  }
  writer_.write(ComposeDepthVideoFrame(r, s, d, range_));
  ++frames_;
}

void DepthVideoWriter::Close() {
  if (!writer_.isOpened()) return;
  writer_.release();
  file_->Commit();
}

FrameProgress::FrameProgress(int64_t total, double min_interval_s)
    : total_(total), min_interval_s_(min_interval_s), start_(std::chrono::steady_clock::now()) {}

std::string FrameProgress::Tick() {
  return TickAt(std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count());
}

std::string FrameProgress::TickAt(double elapsed_s) {
  ++done_;
  const bool last = done_ >= total_;
  if (!last && last_report_s_ >= 0 && elapsed_s - last_report_s_ < min_interval_s_) return "";
  last_report_s_ = elapsed_s;
  const double per_frame_s = elapsed_s / std::max<int64_t>(done_, 1);
  char line[160];
  std::snprintf(line, sizeof(line), "%lld/%lld frames (%.0f %%), %.2f s/frame, ", static_cast<long long>(done_),
                static_cast<long long>(total_), 100.0 * done_ / std::max<int64_t>(total_, 1), per_frame_s);
  return std::string(line) + (last ? "done in " + FormatDurationS(elapsed_s)
                                   : "ETA " + FormatDurationS(per_frame_s * static_cast<double>(total_ - done_)));
}

std::string FormatDurationS(double seconds) {
  const int64_t s = static_cast<int64_t>(std::llround(std::max(seconds, 0.0)));
  char text[48];
  if (s >= 3600)
    std::snprintf(text, sizeof(text), "%lldh%02lldm", static_cast<long long>(s / 3600), static_cast<long long>(s % 3600 / 60));
  else if (s >= 60)
    std::snprintf(text, sizeof(text), "%lldm%02llds", static_cast<long long>(s / 60), static_cast<long long>(s % 60));
  else
    std::snprintf(text, sizeof(text), "%llds", static_cast<long long>(s));
  return text;
}

}  // namespace rayfusion

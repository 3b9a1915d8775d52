// Writing completed depth for people and for other tools: 16-bit png with a stated scale (KITTI's
// value = metres x 256 by default), colourised depth and error maps (turbo colour map, black = no
// value), and coloured .ply point clouds. Every file is written atomically.
#pragma once

#include <opencv2/core.hpp>

#include <string>

#include "geometry/intrinsics.h"

namespace rayfusion {

class OptionBinder;

struct ColorRange {
  double min_m = 0.0;
  double max_m = 10.0;
};

struct VisualizationOptions {
  // png value per metre: 1000 (mm, as depth cameras write and as the folder reader's data.folder.*_scale
  // read by default, so that infer's output reads back as it is); KITTI's configs write 256 (90 m > 65.5 m).
  double depth_png_scale = 1000.0;
  std::string color_range = "percentile";  // fixed | percentile
  double color_min_m = 0.0, color_max_m = 10.0;
  double percentile_low = 2.0, percentile_high = 98.0;
  bool write_ply = false;
  int ply_stride = 2;
  // infer.* (core/option_binder.h).
  void Bind(OptionBinder& b);
  // The colour range for `depth_m` (fixed, or percentiles of its valid values).
  ColorRange RangeFor(const cv::Mat& depth_m) const;
};

// Depth (CV_32F metres) -> BGR8 turbo image; near = blue... far = red; 0 / invalid = black.
cv::Mat ColorizeDepth(const cv::Mat& depth_m, const ColorRange& range);
// |pred - gt| -> BGR8 image, 0 .. max_error_m mapped through turbo; pixels without GT are black.
cv::Mat ColorizeError(const cv::Mat& pred_m, const cv::Mat& gt_m, double max_error_m);

// Writes uint16 png of round(depth * scale); values above 65535 / scale are clipped (an error is thrown
// if more than 1 % of valid pixels would clip: choose a smaller scale).
void WriteDepthPng16(const std::string& path, const cv::Mat& depth_m, double scale);
// Encodes any image with cv::imencode (the extension picks the format) and writes it atomically
// (core/atomic_file.h); errors name the path.
void WriteImageAtomic(const std::string& path, const cv::Mat& image);
// Binary little-endian .ply with x y z (metres, camera frame) and red green blue, every `stride`-th pixel.
void WritePointCloudPly(const std::string& path, const cv::Mat& depth_m, const cv::Mat& rgb, const Intrinsics& K,
                        int stride);

}  // namespace rayfusion

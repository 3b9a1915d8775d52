#include "eval/depth_visualization.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <vector>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "core/file_util.h"

namespace rayfusion {

namespace fs = std::filesystem;

void VisualizationOptions::Bind(OptionBinder& b) {
  b.Real("infer.depth_png_scale", &depth_png_scale, "written depth png value per metre: 1000 = mm, as the folder reader reads by default (data.folder.*_scale); KITTI configs: 256, as its pngs", 1e-6, 65535.0);
  b.Choice("infer.color_range", &color_range, "depth colourisation range: fixed (color_min_m..color_max_m) or percentile",
           {"fixed", "percentile"});
  b.Real("infer.color_min_m", &color_min_m, "fixed colour range: depth shown as the first colour, metres", 0.0, 1e6);
  b.Real("infer.color_max_m", &color_max_m, "fixed colour range: depth shown as the last colour, metres", 1e-6, 1e6);
  b.Real("infer.color_percentile_low", &percentile_low, "percentile colour range: low percentile", 0.0, 100.0);
  b.Real("infer.color_percentile_high", &percentile_high, "percentile colour range: high percentile", 0.0, 100.0);
  b.Bool("infer.write_ply", &write_ply, "write a coloured .ply point cloud per frame");
  b.Int("infer.ply_stride", &ply_stride, "keep every n-th pixel in each direction in the .ply (pixels)", 1, 1000);
}

ColorRange VisualizationOptions::RangeFor(const cv::Mat& depth_m) const {
  if (color_range == "fixed") return {color_min_m, color_max_m};
  std::vector<float> values;
  values.reserve(depth_m.total());
  for (int y = 0; y < depth_m.rows; ++y)
    for (int x = 0; x < depth_m.cols; ++x)
      if (const float d = depth_m.at<float>(y, x); d > 0) values.push_back(d);
  if (values.empty()) return {color_min_m, color_max_m};
  auto at = [&](double pct) {
    const size_t i = std::min(values.size() - 1, static_cast<size_t>(pct / 100.0 * (values.size() - 1)));
    std::nth_element(values.begin(), values.begin() + i, values.end());
    return static_cast<double>(values[i]);
  };
  ColorRange r{at(percentile_low), at(percentile_high)};
  if (r.max_m <= r.min_m) r.max_m = r.min_m + 1e-3;
  return r;
}

namespace {
cv::Mat Turbo(const cv::Mat& value01, const cv::Mat& valid) {
  cv::Mat u8;
  value01.convertTo(u8, CV_8U, 255.0);
  cv::Mat color;
  cv::applyColorMap(u8, color, cv::COLORMAP_TURBO);
  color.setTo(cv::Scalar(0, 0, 0), ~valid);
  return color;
}
}  // namespace

cv::Mat ColorizeDepth(const cv::Mat& depth_m, const ColorRange& range) {
  RAYFUSION_CHECK(depth_m.type() == CV_32F, "ColorizeDepth: depth must be CV_32F metres");
  cv::Mat v = (depth_m - range.min_m) / std::max(range.max_m - range.min_m, 1e-9);
  cv::min(cv::max(v, 0.0), 1.0, v);
  return Turbo(v, depth_m > 0);
}

cv::Mat ColorizeError(const cv::Mat& pred_m, const cv::Mat& gt_m, double max_error_m) {
  RAYFUSION_CHECK(pred_m.size() == gt_m.size() && pred_m.type() == CV_32F && gt_m.type() == CV_32F,
                  "ColorizeError: prediction and GT must be CV_32F maps of one size");
  cv::Mat err;
  cv::absdiff(pred_m, gt_m, err);
  err /= std::max(max_error_m, 1e-9);
  cv::min(err, 1.0, err);
  return Turbo(err, gt_m > 0);
}

void WriteImageAtomic(const std::string& path, const cv::Mat& image) {
  // Encoded in memory (the extension picks the encoder), then written through the one atomic writer.
  const std::string ext = fs::path(path).extension().string();
  RAYFUSION_CHECK(!ext.empty(), path, ": cannot write an image without an extension (.png, .jpg)");
  std::vector<uchar> encoded;
  bool ok = false;
  try {
    ok = cv::imencode(ext, image, encoded);
  } catch (const cv::Exception& e) {
    Fail(path, ": cannot encode the ", image.cols, "x", image.rows, " image as ", ext, ": ", e.what());
  }
  RAYFUSION_CHECK(ok, path, ": cannot encode the ", image.cols, "x", image.rows, " image as ", ext);
  AtomicWriteFile(path, std::string(encoded.begin(), encoded.end()));
}

void WriteDepthPng16(const std::string& path, const cv::Mat& depth_m, double scale) {
  RAYFUSION_CHECK(depth_m.type() == CV_32F, "WriteDepthPng16: depth must be CV_32F metres");
  RAYFUSION_CHECK(scale > 0, "WriteDepthPng16: scale must be positive");
  const double max_m = 65535.0 / scale;
  const int valid = cv::countNonZero(depth_m > 0);
  const int clipped = cv::countNonZero(depth_m > max_m);
  RAYFUSION_CHECK(valid == 0 || clipped <= valid / 100, path, ": ", clipped, " of ", valid, " depths exceed ", max_m,
                  " m, the largest a 16-bit png holds at scale ", scale, "; lower infer.depth_png_scale");
  cv::Mat u16;
  depth_m.convertTo(u16, CV_16U, scale);  // saturates at 65535
  WriteImageAtomic(path, u16);
}

void WritePointCloudPly(const std::string& path, const cv::Mat& depth_m, const cv::Mat& rgb, const Intrinsics& K,
                        int stride) {
  RAYFUSION_CHECK(depth_m.type() == CV_32F && rgb.type() == CV_8UC3 && depth_m.size() == rgb.size(),
                  "WritePointCloudPly: need CV_32F depth and CV_8UC3 RGB of one size");
  std::vector<char> body;
  int64_t count = 0;
  for (int v = 0; v < depth_m.rows; v += stride)
    for (int u = 0; u < depth_m.cols; u += stride) {
      const float z = depth_m.at<float>(v, u);
      if (!(z > 0)) continue;
      const float xyz[3] = {static_cast<float>((u - K.cx_px) / K.fx_px * z), static_cast<float>((v - K.cy_px) / K.fy_px * z), z};
      const cv::Vec3b c = rgb.at<cv::Vec3b>(v, u);
      body.insert(body.end(), reinterpret_cast<const char*>(xyz), reinterpret_cast<const char*>(xyz) + sizeof(xyz));
      body.push_back(static_cast<char>(c[0]));
      body.push_back(static_cast<char>(c[1]));
      body.push_back(static_cast<char>(c[2]));
      ++count;
    }
  std::string content = StrCat("ply\nformat binary_little_endian 1.0\ncomment RayFusion completed depth, metres, camera frame\n",
                               "element vertex ", count, "\nproperty float x\nproperty float y\nproperty float z\n",
                               "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n");
  content.append(body.data(), body.size());
  AtomicWriteFile(path, content);
}

}  // namespace rayfusion

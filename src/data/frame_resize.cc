#include "data/frame_resize.h"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdint>
#include <limits>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "data/sparse_sampler.h"

namespace rayfusion {

namespace {

constexpr const char* kFactorKey = "data.resize.factor";
constexpr const char* kWidthKey = "data.resize.width";
constexpr const char* kHeightKey = "data.resize.height";

std::string KeyWithSource(const Config& cfg, const std::string& key) {
  return StrCat(key, "=", cfg.ToYamlValue(key), " (from ", cfg.Entry(key).source, ")");
}

// One image axis resized from n to m pixels, in integer arithmetic so that the source-to-output map and the
// footprints agree exactly (no rounding drift between the dense and the sparse resampling). Source pixel x
// has its centre at output coordinate (x + 0.5) m / n - 0.5.
class Axis {
 public:
  Axis(int n, int m) : n_(n), m_(m), first_(m), end_(m), centre_(m) {
    for (int u = 0; u < m; ++u) {
      centre_[u] = (u + 0.5) * n / m - 0.5;
      if (m > n) {  // enlarging: the footprint is the nearest source pixel, round(centre)
        first_[u] = std::min<int>(n - 1, static_cast<int>((2 * int64_t{u} + 1) * n / (2 * int64_t{m})));
        end_[u] = first_[u] + 1;
      }
    }
    if (m <= n) {  // shrinking: the footprint is every source pixel whose centre lies in output pixel u
      for (int u = 0; u < m; ++u) first_[u] = n, end_[u] = 0;
      for (int x = 0; x < n; ++x) {
        const int u = Output(x);
        first_[u] = std::min(first_[u], x);
        end_[u] = std::max(end_[u], x + 1);
      }
    }
  }

  // The output pixel containing source pixel x's centre (enlarging: the one nearest to it):
  // floor((x + 0.5) m / n). Distinct x give distinct outputs when m >= n, so nothing is duplicated.
  int Output(int x) const {
    return std::min<int>(m_ - 1, static_cast<int>((2 * int64_t{x} + 1) * m_ / (2 * int64_t{n_})));
  }
  int First(int u) const { return first_[u]; }
  int End(int u) const { return end_[u]; }
  // Output pixel u's centre in source coordinates.
  double Centre(int u) const { return centre_[u]; }

 private:
  int n_, m_;
  std::vector<int> first_, end_;
  std::vector<double> centre_;
};

void CheckDepthMap(const cv::Mat& depth_m, const char* what) {
  RAYFUSION_CHECK(depth_m.type() == CV_32FC1, what, ": expected a CV_32F depth map in metres, got type ",
                  depth_m.type());
}

}  // namespace

cv::Size ResizeOptions::OutputSize(cv::Size input) const {
  if (width_px > 0) return {width_px, height_px};
  const cv::Size out(static_cast<int>(std::lround(input.width * factor)),
                     static_cast<int>(std::lround(input.height * factor)));
  RAYFUSION_CHECK(out.width > 0 && out.height > 0, kFactorKey, "=", factor, " turns a ", input.width, "x",
                  input.height, " frame into ", out.width, "x", out.height, " pixels");
  return out;
}

std::string ResizeOptions::Describe() const {
  if (width_px > 0) return StrCat(kWidthKey, "=", width_px, ", ", kHeightKey, "=", height_px);
  return StrCat(kFactorKey, "=", factor);
}

void ResizeOptions::Bind(OptionBinder& b) {
  // Applied by BuildDataset to every reader's frames: a factor or a target size.
  b.Real(kFactorKey, &factor,
         "scale every frame at load by this ratio: round(W*f) x round(H*f) pixels, K scaled with the pixel-centre "
         "convention (0.5 = half width and height; 1 = off; not with data.resize.height/width)", 1e-3, 4.0);
  b.Int(kHeightKey, &height_px, "resize every frame at load to this height in pixels (0 = off; set with data.resize.width)",
        0, 100000);
  b.Int(kWidthKey, &width_px, "resize every frame at load to this width in pixels (0 = off; set with data.resize.height)",
        0, 100000);
  const Config& cfg = b.config();
  RAYFUSION_CHECK((width_px > 0) == (height_px > 0), KeyWithSource(cfg, kWidthKey), " and ",
                  KeyWithSource(cfg, kHeightKey), ": a target size needs both (pixels), or neither (0 = off)");
  RAYFUSION_CHECK(factor == 1.0 || width_px == 0, KeyWithSource(cfg, kFactorKey), " and a target size ",
                  KeyWithSource(cfg, kWidthKey), ", ", KeyWithSource(cfg, kHeightKey),
                  " are both set: use one (factor 1 = off, or width = height = 0)");
}

cv::Mat ResizeDenseDepth(const cv::Mat& depth_m, cv::Size out) {
  CheckDepthMap(depth_m, "ResizeDenseDepth");
  const Axis ax(depth_m.cols, out.width), ay(depth_m.rows, out.height);
  cv::Mat result(out, CV_32FC1, cv::Scalar(0));
  for (int v = 0; v < out.height; ++v) {
    const double cy = ay.Centre(v);
    float* dst = result.ptr<float>(v);
    for (int u = 0; u < out.width; ++u) {
      const double cx = ax.Centre(u);
      double best_d2 = std::numeric_limits<double>::infinity();
      for (int y = ay.First(v); y < ay.End(v); ++y) {
        const float* src = depth_m.ptr<float>(y);
        for (int x = ax.First(u); x < ax.End(u); ++x) {
          if (!(src[x] > 0.0f)) continue;
          const double d2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
          if (d2 < best_d2) best_d2 = d2, dst[u] = src[x];  // strict: ties keep the first in row order
        }
      }
    }
  }
  return result;
}

cv::Mat ResizeSparseDepth(const cv::Mat& depth_m, cv::Size out) {
  CheckDepthMap(depth_m, "ResizeSparseDepth");
  const Axis ax(depth_m.cols, out.width), ay(depth_m.rows, out.height);
  cv::Mat result(out, CV_32FC1, cv::Scalar(0));
  // Squared distance (source pixels) of the sample kept in each output pixel to that pixel's centre.
  cv::Mat best_d2(out, CV_64FC1, cv::Scalar(std::numeric_limits<double>::infinity()));
  for (int y = 0; y < depth_m.rows; ++y) {
    const float* src = depth_m.ptr<float>(y);
    const int v = ay.Output(y);
    const double dy = y - ay.Centre(v);
    for (int x = 0; x < depth_m.cols; ++x) {
      if (!(src[x] > 0.0f)) continue;
      const int u = ax.Output(x);
      const double dx = x - ax.Centre(u);
      double& best = best_d2.at<double>(v, u);
      if (dx * dx + dy * dy < best) best = dx * dx + dy * dy, result.at<float>(v, u) = src[x];
    }
  }
  return result;
}

void ResizeFrame(Frame& frame, int out_w, int out_h) {
  RAYFUSION_CHECK(out_w > 0 && out_h > 0, DescribeFrame(frame), ": resize to ", out_w, "x", out_h,
                  " pixels (must be positive)");
  RAYFUSION_CHECK(frame.rgb.type() == CV_8UC3, DescribeFrame(frame), ": resize needs CV_8UC3 colour, got type ",
                  frame.rgb.type());
  const cv::Size in = frame.rgb.size(), out(out_w, out_h);
  for (const auto& [map, name] : {std::pair{&frame.sparse_depth_m, "sparse depth"},
                                  std::pair{&frame.gt_depth_m, "ground-truth depth"}}) {
    if (map->empty()) continue;
    RAYFUSION_CHECK(map->size() == in && map->type() == CV_32FC1, DescribeFrame(frame), ": ", name, " is ",
                    map->cols, "x", map->rows, " of type ", map->type(), ", colour ", in.width, "x", in.height,
                    ": cannot resize maps of different sizes or a depth that is not CV_32F metres");
  }
  if (in == out) return;

  cv::Mat rgb;
  const bool shrinking = out.width <= in.width && out.height <= in.height;
  cv::resize(frame.rgb, rgb, out, 0, 0, shrinking ? cv::INTER_AREA : cv::INTER_LINEAR);
  frame.rgb = rgb;
  if (!frame.sparse_depth_m.empty()) frame.sparse_depth_m = ResizeSparseDepth(frame.sparse_depth_m, out);
  if (!frame.gt_depth_m.empty()) frame.gt_depth_m = ResizeDenseDepth(frame.gt_depth_m, out);
  frame.K = frame.K.Resized(in.width, in.height, out.width, out.height);
}

ResizedDataset::ResizedDataset(std::unique_ptr<SequenceDataset> inner, const ResizeOptions& options)
    : inner_(std::move(inner)), options_(options) {}

Frame ResizedDataset::LoadFrame(int64_t sequence, int64_t frame) const {
  Frame f = inner_->LoadFrame(sequence, frame);
  const cv::Size in = f.rgb.size();
  const cv::Size out = options_.OutputSize(in);
  ResizeFrame(f, out.width, out.height);
  std::lock_guard<std::mutex> lock(sizes_mutex_);
  sizes_seen_.emplace(in.width, in.height, out.width, out.height);
  return f;
}

std::vector<std::string> ResizedDataset::Notes() const {
  std::vector<std::string> notes = inner_->Notes();
  std::lock_guard<std::mutex> lock(sizes_mutex_);
  if (sizes_seen_.empty()) {
    notes.push_back(options_.width_px > 0
                        ? StrCat("frames resized at load to ", options_.width_px, "x", options_.height_px, " (",
                                 options_.Describe(), ")")
                        : StrCat("frames resized at load to round(W*", options_.factor, ") x round(H*",
                                 options_.factor, ") (", options_.Describe(), ")"));
    return notes;
  }
  // A few size pairs are informative; a reader with many frame sizes gets a count for the rest.
  constexpr size_t kMaxListed = 4;
  std::string sizes;
  size_t listed = 0;
  for (const auto& [in_w, in_h, out_w, out_h] : sizes_seen_) {
    if (listed == kMaxListed) break;
    sizes += StrCat(listed++ ? ", " : "", in_w, "x", in_h, " to ", out_w, "x", out_h);
  }
  if (sizes_seen_.size() > kMaxListed) sizes += StrCat(" and ", sizes_seen_.size() - kMaxListed, " more sizes");
  notes.push_back(StrCat("frames resized from ", sizes, " (", options_.Describe(), ")"));
  return notes;
}

}  // namespace rayfusion

#include "data/sparse_sampler.h"

#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <vector>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"

namespace rayfusion {

const char* SparsePolicyName(SparsePolicy policy) {
  switch (policy) {
    case SparsePolicy::kDataset: return "dataset";
    case SparsePolicy::kRandomPoints: return "random_points";
    case SparsePolicy::kDensity: return "density";
    case SparsePolicy::kScanlines: return "scanlines";
    case SparsePolicy::kKeypoints: return "keypoints";
  }
  return "?";
}

SparsePolicy ParseSparsePolicy(const std::string& name, const std::string& key) {
  if (name == "dataset") return SparsePolicy::kDataset;
  if (name == "random_points") return SparsePolicy::kRandomPoints;
  if (name == "density") return SparsePolicy::kDensity;
  if (name == "scanlines") return SparsePolicy::kScanlines;
  if (name == "keypoints") return SparsePolicy::kKeypoints;
  Fail(key, ": unknown sparse policy '", name, "' (known: dataset, random_points, density, scanlines, keypoints)");
}

void SparseSamplerOptions::Bind(OptionBinder& b) {
  b.Enum("data.sparse.policy", &policy,
         "sparse input policy: dataset (the dataset's own sparse maps) | random_points (N valid GT pixels) | "
         "density (a percentage of valid GT pixels) | scanlines (LiDAR-like rows) | keypoints (GT at image corners, "
         "as a VIO front end tracks them)",
         {{"dataset", SparsePolicy::kDataset},
          {"random_points", SparsePolicy::kRandomPoints},
          {"density", SparsePolicy::kDensity},
          {"scanlines", SparsePolicy::kScanlines},
          {"keypoints", SparsePolicy::kKeypoints}});
  b.Int("data.sparse.num_points", &num_points, "random_points, keypoints: samples per frame (paper ScanNet: 300)", 1, kUnbounded);
  b.Real("data.sparse.density_percent", &density_percent, "density: percent of valid GT pixels kept", 0.0001, 100.0);
  b.Int("data.sparse.num_lines", &num_lines, "scanlines: number of LiDAR beams (image rows sampled)", 1, 4096);
  b.Real("data.sparse.line_keep_fraction", &line_keep_fraction, "scanlines: fraction of pixels kept along each beam", 0.0001, 1.0);
  b.Real("data.sparse.keypoint_min_distance_px", &keypoint_min_distance_px,
         "keypoints: minimum distance between two corners, pixels (OpenCV goodFeaturesToTrack)", 1.0, 10000.0);
  b.Real("data.sparse.keypoint_quality", &keypoint_quality,
         "keypoints: corner response threshold relative to the frame's strongest corner", 1e-6, 1.0);
}

void EvalSparseOptions::Bind(OptionBinder& b) {
  b.Choice("data.eval_sparse.policy", &policy, "sparse policy at evaluation: same (as data.sparse) or one of its policies",
           {"same", "dataset", "random_points", "density", "scanlines", "keypoints"});
  b.Int("data.eval_sparse.num_points", &num_points, "eval random_points / keypoints: samples per frame", 1, kUnbounded);
  b.Real("data.eval_sparse.density_percent", &density_percent, "eval density: percent of valid GT pixels kept", 0.0001, 100.0);
  b.Real("data.eval_sparse.keep_share", &keep_share,
         "share of the policy's sparse samples kept at evaluation, whatever the policy (1 = all; 0.1 = a tenth of "
         "KITTI's own LiDAR points)", 1e-6, 1.0);
}

SparseSamplerOptions SparseSamplerOptions::FromConfig(const Config& cfg, bool eval) {
  SparseSamplerOptions o = ReadOptions<SparseSamplerOptions>(cfg);
  if (!eval) return o;
  const EvalSparseOptions e = ReadOptions<EvalSparseOptions>(cfg);
  o.keep_share = e.keep_share;
  if (e.policy == "same") return o;
  o.policy = ParseSparsePolicy(e.policy, "data.eval_sparse.policy");
  o.num_points = e.num_points;
  o.density_percent = e.density_percent;
  return o;
}

std::string SparseSamplerOptions::ToString() const {
  const std::string kept = keep_share < 1.0 ? StrCat(", keeping ", keep_share, " of them") : std::string();
  return PolicyString() + kept;
}

std::string SparseSamplerOptions::PolicyString() const {
  switch (policy) {
    case SparsePolicy::kDataset: return "dataset (the dataset's own sparse maps)";
    case SparsePolicy::kRandomPoints: return StrCat("random_points (", num_points, " valid GT pixels)");
    case SparsePolicy::kDensity: return StrCat("density (", density_percent, " % of valid GT pixels)");
    case SparsePolicy::kScanlines:
      return StrCat("scanlines (", num_lines, " rows, keeping ", line_keep_fraction, " of valid pixels)");
    case SparsePolicy::kKeypoints:
      return StrCat("keypoints (", num_points, " image corners with valid GT, at least ", keypoint_min_distance_px,
                    " px apart)");
  }
  return "?";
}

std::string DescribeFrame(const Frame& frame) {
  return StrCat("sequence '", frame.sequence_id, "' frame ", frame.index, " (id ", frame.frame_id, ")");
}

namespace {

// Flat indices of the valid (positive, finite) ground-truth pixels.
std::vector<int> ValidPixels(const cv::Mat& gt, int row_begin, int row_end) {
  std::vector<int> valid;
  for (int v = row_begin; v < row_end; ++v) {
    const float* row = gt.ptr<float>(v);
    for (int u = 0; u < gt.cols; ++u)
      if (row[u] > 0.0f && std::isfinite(row[u])) valid.push_back(v * gt.cols + u);
  }
  return valid;
}

// Moves `k` uniformly chosen elements (without replacement) to the front of `items` (partial Fisher-Yates).
void ChooseFront(std::vector<int>& items, size_t k, SplitMix64& rng) {
  k = std::min(k, items.size());
  for (size_t i = 0; i < k; ++i) {
    const size_t j = i + rng.Below(items.size() - i);
    std::swap(items[i], items[j]);
  }
}

void CopySamples(const cv::Mat& gt, const std::vector<int>& indices, size_t count, cv::Mat& sparse) {
  const float* src = gt.ptr<float>(0);
  float* dst = sparse.ptr<float>(0);
  for (size_t i = 0; i < count; ++i) dst[indices[i]] = src[indices[i]];
}

std::atomic<bool> g_logged_few_valid{false};

// data.sparse.policy=scanlines: num_lines rows of the ground truth (one jitter per frame), each keeping
// line_keep_fraction of its valid pixels.
void SampleScanlines(const Frame& frame, const SparseSamplerOptions& options, SplitMix64& rng, cv::Mat& sparse) {
  const cv::Mat& gt = frame.gt_depth_m;
  const int lines = static_cast<int>(std::min<int64_t>(options.num_lines, gt.rows));
  const double spacing = static_cast<double>(gt.rows) / lines;
  // One jitter per frame (the sensor's pitch wobbles), at most a quarter of the line spacing.
  const double jitter = rng.Uniform(-0.25, 0.25) * spacing;
  for (int j = 0; j < lines; ++j) {
    const int v = std::clamp(static_cast<int>(std::floor((j + 0.5) * spacing + jitter)), 0, gt.rows - 1);
    std::vector<int> valid = ValidPixels(gt, v, v + 1);
    const size_t k = static_cast<size_t>(std::llround(valid.size() * options.line_keep_fraction));
    ChooseFront(valid, k, rng);
    CopySamples(gt, valid, k, sparse);
  }
  RAYFUSION_CHECK(cv::countNonZero(sparse) > 0, DescribeFrame(frame), ": no valid ground-truth pixel on any of the ",
                  lines, " scanlines");
}

// data.sparse.policy=keypoints: a seeded choice of num_points image corners on valid ground truth.
void SampleKeypoints(const Frame& frame, const SparseSamplerOptions& options, SplitMix64& rng, cv::Mat& sparse) {
  const cv::Mat& gt = frame.gt_depth_m;
  RAYFUSION_CHECK(frame.rgb.type() == CV_8UC3 && frame.rgb.size() == gt.size(), DescribeFrame(frame),
                  ": sparse policy 'keypoints' needs an 8-bit colour image of the ground truth's size");
  cv::Mat gray;
  cv::cvtColor(frame.rgb, gray, cv::COLOR_RGB2GRAY);
  // Twice the count of the strongest corners, of which a seeded choice of those on valid ground truth
  // is kept: a tracker's set varies from frame to frame as tracks are lost and found.
  std::vector<cv::Point2f> corners;
  cv::goodFeaturesToTrack(gray, corners, static_cast<int>(std::min<int64_t>(2 * options.num_points, 1 << 20)),
                          options.keypoint_quality, options.keypoint_min_distance_px);
  std::vector<int> on_gt;
  for (const cv::Point2f& c : corners) {
    const int u = std::clamp(static_cast<int>(std::lround(c.x)), 0, gt.cols - 1);
    const int v = std::clamp(static_cast<int>(std::lround(c.y)), 0, gt.rows - 1);
    const float d = gt.at<float>(v, u);
    if (d > 0.0f && std::isfinite(d)) on_gt.push_back(v * gt.cols + u);
  }
  std::sort(on_gt.begin(), on_gt.end());
  on_gt.erase(std::unique(on_gt.begin(), on_gt.end()), on_gt.end());
  RAYFUSION_CHECK(!on_gt.empty(), DescribeFrame(frame), ": none of the ", corners.size(),
                  " image corners found has valid ground truth (a textureless or all-invalid frame)");
  const size_t k = static_cast<size_t>(options.num_points);
  ChooseFront(on_gt, k, rng);
  CopySamples(gt, on_gt, std::min(k, on_gt.size()), sparse);
}

}  // namespace

cv::Mat KeepShareOfValidPixels(const cv::Mat& depth_m, double share, SplitMix64& rng) {
  RAYFUSION_CHECK(depth_m.type() == CV_32F && depth_m.isContinuous(),
                  "KeepShareOfValidPixels: expected a continuous CV_32F depth map");
  std::vector<int> valid = ValidPixels(depth_m, 0, depth_m.rows);
  const size_t k = std::max<size_t>(1, static_cast<size_t>(std::llround(valid.size() * share)));
  ChooseFront(valid, k, rng);
  cv::Mat kept = cv::Mat::zeros(depth_m.size(), CV_32F);
  CopySamples(depth_m, valid, std::min(k, valid.size()), kept);
  return kept;
}

SparseSampler::SparseSampler(SparseSamplerOptions options) : options_(options) {
  RAYFUSION_CHECK(options_.num_points >= 1, "sparse sampler: num_points must be >= 1, got ", options_.num_points);
  RAYFUSION_CHECK(options_.density_percent > 0 && options_.density_percent <= 100,
                  "sparse sampler: density_percent must be in (0, 100], got ", options_.density_percent);
  RAYFUSION_CHECK(options_.num_lines >= 1, "sparse sampler: num_lines must be >= 1, got ", options_.num_lines);
  RAYFUSION_CHECK(options_.line_keep_fraction > 0 && options_.line_keep_fraction <= 1,
                  "sparse sampler: line_keep_fraction must be in (0, 1], got ", options_.line_keep_fraction);
  RAYFUSION_CHECK(options_.keep_share > 0 && options_.keep_share <= 1,
                  "sparse sampler: keep_share must be in (0, 1], got ", options_.keep_share);
  RAYFUSION_CHECK(options_.keypoint_min_distance_px >= 1 && options_.keypoint_quality > 0 && options_.keypoint_quality <= 1,
                  "sparse sampler: keypoint_min_distance_px must be >= 1 and keypoint_quality in (0, 1], got ",
                  options_.keypoint_min_distance_px, " and ", options_.keypoint_quality);
}

void SparseSampler::Apply(Frame& frame, uint64_t seed) const {
  ApplyPolicy(frame, seed);
  if (options_.keep_share >= 1.0) return;
  SplitMix64 rng = FrameRng(seed, 0x4EE95ULL, frame.sequence_id, frame.index);
  frame.sparse_depth_m = KeepShareOfValidPixels(frame.sparse_depth_m, options_.keep_share, rng);
}

void SparseSampler::ApplyPolicy(Frame& frame, uint64_t seed) const {
  if (options_.policy == SparsePolicy::kDataset) {
    RAYFUSION_CHECK(!frame.sparse_depth_m.empty() && frame.sparse_depth_m.type() == CV_32F,
                    DescribeFrame(frame), ": sparse policy 'dataset' needs the dataset's sparse map, but the frame has ",
                    frame.sparse_depth_m.empty() ? "none" : "one that is not CV_32F metres");
    RAYFUSION_CHECK(cv::countNonZero(frame.sparse_depth_m > 0) > 0, DescribeFrame(frame),
                    ": the dataset's sparse depth map holds no sample (all zero); the model needs sparse input");
    return;
  }
  const char* name = SparsePolicyName(options_.policy);
  RAYFUSION_CHECK(!frame.gt_depth_m.empty(), DescribeFrame(frame), ": sparse policy '", name,
                  "' samples the ground truth, but this dataset has none; use data.sparse.policy=dataset");
  RAYFUSION_CHECK(frame.gt_depth_m.type() == CV_32F && frame.gt_depth_m.isContinuous(), DescribeFrame(frame),
                  ": ground truth must be a continuous CV_32F map in metres");
  const cv::Mat& gt = frame.gt_depth_m;
  SplitMix64 rng(MixSeed(MixSeed(seed, HashString(frame.sequence_id)), static_cast<uint64_t>(frame.index)));
  cv::Mat sparse = cv::Mat::zeros(gt.size(), CV_32F);

  switch (options_.policy) {
    case SparsePolicy::kRandomPoints: {
      std::vector<int> valid = ValidPixels(gt, 0, gt.rows);
      RAYFUSION_CHECK(!valid.empty(), DescribeFrame(frame), ": no valid ground-truth pixel to sample sparse depth from");
      const size_t k = static_cast<size_t>(options_.num_points);
      if (valid.size() < k && !g_logged_few_valid.exchange(true))
        spdlog::warn("{}: only {} valid ground-truth pixels for {} random points: taking all (logged once)",
                     DescribeFrame(frame), valid.size(), k);
      ChooseFront(valid, k, rng);
      CopySamples(gt, valid, std::min(k, valid.size()), sparse);
      break;
    }
    case SparsePolicy::kDensity:
      sparse = KeepShareOfValidPixels(gt, options_.density_percent / 100.0, rng);
      RAYFUSION_CHECK(cv::countNonZero(sparse) > 0, DescribeFrame(frame),
                      ": no valid ground-truth pixel to sample sparse depth from");
      break;
    case SparsePolicy::kScanlines:
      SampleScanlines(frame, options_, rng, sparse);
      break;
    case SparsePolicy::kKeypoints:
      SampleKeypoints(frame, options_, rng, sparse);
      break;
    case SparsePolicy::kDataset: break;
  }
  frame.sparse_depth_m = sparse;
}

}  // namespace rayfusion

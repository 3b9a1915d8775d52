#include "eval/depth_metrics.h"

#include <algorithm>
#include <cmath>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "data/data_options.h"

namespace rayfusion {

void MetricOptions::Bind(OptionBinder& b) {
  b.Choice("eval.units", &units, "metric units: auto (mm & 1/km for void/kitti, m & 1/m otherwise) | mm | m", {"auto", "mm", "m"});
  b.Real("eval.depth_min_m", &depth_min_m, "GT depths at or below this are not evaluated, metres (paper VOID 0.2)", 0.0, 1e6);
  b.Real("eval.depth_max_m", &depth_max_m, "GT depths above this are not evaluated, metres (paper VOID 5, ScanNet 10, KITTI 1e6)", 1e-6, 1e7);
  b.Reals("eval.distance_bands_m", &distance_bands_m,
          "edges of distance bands scored on their own besides the whole range, metres, ascending (KITTI: [0, 20, "
          "40, 80]; empty = none)", 0.0, 1e7);
  if (!b.declaring()) {
    RAYFUSION_CHECK(distance_bands_m.empty() || distance_bands_m.size() >= 2,
                    "eval.distance_bands_m: need at least two edges (one band), got ", distance_bands_m.size());
    for (size_t i = 1; i < distance_bands_m.size(); ++i)
      RAYFUSION_CHECK(distance_bands_m[i] > distance_bands_m[i - 1], "eval.distance_bands_m: edges must ascend, got ",
                      distance_bands_m[i - 1], " then ", distance_bands_m[i]);
  }
  if (!b.declaring() && units == "auto") {
    const std::string data = ReadOptions<DataOptions>(b.config()).name;
    units = (data == "void" || data == "kitti") ? "mm" : "m";
  }
}

DepthMetrics ComputeDepthMetrics(const torch::Tensor& prediction_m, const torch::Tensor& gt_m,
                                 const MetricOptions& options) {
  // Same image size; leading singleton dimensions (1 x 1 x H x W against H x W) may differ.
  const bool same_shape = prediction_m.numel() == gt_m.numel() && prediction_m.dim() > 0 && gt_m.dim() > 0 &&
                          prediction_m.size(-1) == gt_m.size(-1) &&
                          (prediction_m.dim() < 2 || gt_m.dim() < 2 || prediction_m.size(-2) == gt_m.size(-2));
  RAYFUSION_CHECK(same_shape, "metrics: prediction ", prediction_m.sizes(), " and ground truth ", gt_m.sizes(),
                  " differ in shape");
  const torch::Tensor pred = prediction_m.detach().to(torch::kCPU, torch::kFloat64).flatten();
  const torch::Tensor gt = gt_m.detach().to(torch::kCPU, torch::kFloat64).flatten();
  const torch::Tensor valid = (gt > options.depth_min_m) & (gt <= options.depth_max_m) & (gt > 0);
  DepthMetrics m;
  m.valid_pixels = valid.sum().item<int64_t>();
  if (m.valid_pixels == 0) return m;
  const torch::Tensor p = pred.masked_select(valid);
  const torch::Tensor g = gt.masked_select(valid);
  RAYFUSION_CHECK(torch::isfinite(p).all().item<bool>(), "metrics: the prediction contains NaN or infinity");
  const torch::Tensor err = p - g;
  const double ds = options.DistanceScale(), is = options.InverseScale();
  m.mae = err.abs().mean().item<double>() * ds;
  m.rmse = err.pow(2).mean().sqrt().item<double>() * ds;
  const torch::Tensor inv_err = 1.0 / p.clamp_min(options.min_prediction_m) - 1.0 / g;
  m.imae = inv_err.abs().mean().item<double>() * is;
  m.irmse = inv_err.pow(2).mean().sqrt().item<double>() * is;
  m.rel = (err.abs() / g).mean().item<double>();
  const torch::Tensor ratio = torch::max(p / g, g / p.clamp_min(options.min_prediction_m));
  m.delta1 = (ratio < 1.25).to(torch::kFloat64).mean().item<double>();
  m.delta2 = (ratio < 1.25 * 1.25).to(torch::kFloat64).mean().item<double>();
  m.delta3 = (ratio < 1.25 * 1.25 * 1.25).to(torch::kFloat64).mean().item<double>();
  return m;
}

std::vector<DepthMetrics> ComputeBandMetrics(const torch::Tensor& prediction_m, const torch::Tensor& gt_m,
                                             const MetricOptions& options) {
  std::vector<DepthMetrics> bands;
  for (size_t i = 0; i + 1 < options.distance_bands_m.size(); ++i) {
    MetricOptions band = options;
    band.depth_min_m = std::max(options.depth_min_m, options.distance_bands_m[i]);
    band.depth_max_m = std::min(options.depth_max_m, options.distance_bands_m[i + 1]);
    bands.push_back(band.depth_max_m > band.depth_min_m ? ComputeDepthMetrics(prediction_m, gt_m, band) : DepthMetrics{});
  }
  return bands;
}

void MetricAccumulator::Add(const DepthMetrics& m) {
  if (m.valid_pixels == 0) return;
  const bool pooled = pooling_ == Pooling::kPooledOverPixels;
  const double w = pooled ? static_cast<double>(m.valid_pixels) : 1.0;
  for (const DepthMetricField& f : kDepthMetricFields) {
    const double v = m.*f.value;
    sum_.*f.value += w * (pooled && f.root_mean_square ? v * v : v);
  }
  sum_.valid_pixels += m.valid_pixels;
  weight_ += w;
  ++frames_;
}

DepthMetrics MetricAccumulator::Mean() const {
  DepthMetrics m;
  if (frames_ == 0) return m;
  const bool pooled = pooling_ == Pooling::kPooledOverPixels;
  for (const DepthMetricField& f : kDepthMetricFields) {
    const double mean = sum_.*f.value / weight_;
    m.*f.value = pooled && f.root_mean_square ? std::sqrt(mean) : mean;
  }
  m.valid_pixels = sum_.valid_pixels;
  return m;
}

}  // namespace rayfusion

// Depth-completion metrics per image, averaged over images (the KITTI / VOID / ScanNet convention):
// MAE, RMSE, iMAE, iRMSE, plus REL and delta < 1.25^k. Units: "mm" gives MAE/RMSE in mm and iMAE/iRMSE
// in 1/km (KITTI, VOID); "m" gives m and 1/m (ScanNet). Only pixels with depth_min_m < gt <= depth_max_m
// are evaluated. eval.distance_bands_m adds the same metrics per distance band (KITTI: 0-20, 20-40, 40-80 m),
// pooled over each band's pixels.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

namespace rayfusion {

class OptionBinder;

struct MetricOptions {
  double depth_min_m = 0.0;    // GT at or below is ignored
  double depth_max_m = 10.0;   // GT above is ignored
  // "m" or "mm"; "auto" (the default) is resolved when read from a config: mm for data.name void / kitti,
  // m otherwise (unresolved it scores as m).
  std::string units = "auto";
  // Predictions are clamped to at least this depth before inversion (no division by zero), metres.
  double min_prediction_m = 1e-3;
  // Ascending band edges in metres: band i scores GT in (edges[i], edges[i+1]] (and in the range above) on
  // its own. Empty: no bands.
  std::vector<double> distance_bands_m;

  // eval.depth_min_m, eval.depth_max_m, eval.units (core/option_binder.h).
  void Bind(OptionBinder& b);
  double DistanceScale() const { return units == "mm" ? 1000.0 : 1.0; }
  // Inverse depth in 1/m times this gives 1/km for "mm" units.
  double InverseScale() const { return units == "mm" ? 1000.0 : 1.0; }
  std::string DistanceUnit() const { return units == "mm" ? "mm" : "m"; }
  std::string InverseUnit() const { return units == "mm" ? "1/km" : "1/m"; }
};

struct DepthMetrics {
  double mae = 0, rmse = 0, imae = 0, irmse = 0, rel = 0, delta1 = 0, delta2 = 0, delta3 = 0;
  int64_t valid_pixels = 0;
};

// The depth metrics, in file order (kDepthMetricFields' order).
enum class DepthMetric { kMae, kRmse, kImae, kIrmse, kRel, kDelta1, kDelta2, kDelta3 };

// One depth metric as everything that handles them sees it: the accumulator, the JSON records and
// per_frame.csv (eval/metrics_record.h), the report's tables and, through report_data.json, its plots.
// Adding a metric: a member of DepthMetrics, its value in ComputeDepthMetrics, a row here.
struct DepthMetricField {
  enum class Unit { kDistance, kInverseDistance, kRatio };
  DepthMetric metric;
  const char* key;              // in every file and the column name of every table made from them
  const char* label;            // in tables and figures, the unit appended
  double DepthMetrics::*value;
  Unit unit;                    // m or mm; 1/m or 1/km; none
  bool root_mean_square;        // pooled over pixels as the root of the mean square (a distance band's RMSE)
  bool per_row;                 // in validation records, per_frame.csv rows, band rows and the report's table
};

inline constexpr DepthMetricField kDepthMetricFields[] = {
    {DepthMetric::kMae, "mae", "MAE", &DepthMetrics::mae, DepthMetricField::Unit::kDistance, false, true},
    {DepthMetric::kRmse, "rmse", "RMSE", &DepthMetrics::rmse, DepthMetricField::Unit::kDistance, true, true},
    {DepthMetric::kImae, "imae", "iMAE", &DepthMetrics::imae, DepthMetricField::Unit::kInverseDistance, false, true},
    {DepthMetric::kIrmse, "irmse", "iRMSE", &DepthMetrics::irmse, DepthMetricField::Unit::kInverseDistance, true, true},
    {DepthMetric::kRel, "rel", "REL", &DepthMetrics::rel, DepthMetricField::Unit::kRatio, false, true},
    {DepthMetric::kDelta1, "delta1", "delta<1.25", &DepthMetrics::delta1, DepthMetricField::Unit::kRatio, false, true},
    {DepthMetric::kDelta2, "delta2", "delta<1.25^2", &DepthMetrics::delta2, DepthMetricField::Unit::kRatio, false, false},
    {DepthMetric::kDelta3, "delta3", "delta<1.25^3", &DepthMetrics::delta3, DepthMetricField::Unit::kRatio, false, false}};

// The field of `metric` (kDepthMetricFields is in DepthMetric order).
inline const DepthMetricField& FieldOf(DepthMetric metric) { return kDepthMetricFields[static_cast<int>(metric)]; }

// One image: prediction and GT in metres, same shape (H x W, 1 x H x W or 1 x 1 x H x W). An image without
// valid GT returns valid_pixels = 0 (callers skip it). A prediction with NaN is an error.
DepthMetrics ComputeDepthMetrics(const torch::Tensor& prediction_m, const torch::Tensor& gt_m,
                                 const MetricOptions& options);

// One image's metrics in each distance band of options.distance_bands_m (band i: GT in (edges[i], edges[i+1]],
// within options' range); a band the image has no GT in has valid_pixels = 0.
std::vector<DepthMetrics> ComputeBandMetrics(const torch::Tensor& prediction_m, const torch::Tensor& gt_m,
                                             const MetricOptions& options);

// Mean over images of the per-image metrics (images with no valid pixel are not counted), or with
// kPooledOverPixels the metrics of all their pixels together (each image weighted by its valid pixels, RMSEs
// combined as root mean squares): what a distance band reports.
class MetricAccumulator {
 public:
  enum class Pooling { kOverImages, kPooledOverPixels };
  explicit MetricAccumulator(Pooling pooling = Pooling::kOverImages) : pooling_(pooling) {}
  void Add(const DepthMetrics& m);
  DepthMetrics Mean() const;
  int64_t frames() const { return frames_; }

 private:
  Pooling pooling_;
  DepthMetrics sum_;  // weighted sums; RMSEs squared when pooled
  double weight_ = 0.0;
  int64_t frames_ = 0;
};

// One distance band's metrics over an evaluation, pooled over the band's pixels in all images (MAE = the mean
// absolute error of those pixels; RMSE = the root of their mean squared error), not a mean over images.
struct DistanceBandMetrics {
  double min_m = 0.0, max_m = 0.0;  // GT in (min_m, max_m]
  DepthMetrics mean;                // valid_pixels: the band's pixels over all images
  int64_t frames = 0;               // images with GT in the band
};

}  // namespace rayfusion

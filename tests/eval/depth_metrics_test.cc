#include "eval/depth_metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iterator>
#include <set>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "support/reader_test_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

TEST(DepthMetrics, HandComputedMetres) {
  // GT (1, 2, 4, 0=invalid), prediction (1.5, 2, 3, 7).
  const auto gt = torch::tensor({1.0f, 2.0f, 4.0f, 0.0f}).view({2, 2});
  const auto pred = torch::tensor({1.5f, 2.0f, 3.0f, 7.0f}).view({2, 2});
  MetricOptions o;
  const DepthMetrics m = ComputeDepthMetrics(pred, gt, o);
  EXPECT_EQ(m.valid_pixels, 3);
  EXPECT_NEAR(m.mae, (0.5 + 0 + 1) / 3.0, 1e-9);
  EXPECT_NEAR(m.rmse, std::sqrt((0.25 + 0 + 1) / 3.0), 1e-9);
  const double i1 = std::abs(1 / 1.5 - 1.0), i3 = std::abs(1 / 3.0 - 1 / 4.0);
  EXPECT_NEAR(m.imae, (i1 + i3) / 3.0, 1e-9);
  EXPECT_NEAR(m.irmse, std::sqrt((i1 * i1 + i3 * i3) / 3.0), 1e-9);
  EXPECT_NEAR(m.rel, (0.5 / 1 + 0 + 1.0 / 4) / 3.0, 1e-9);
  // Ratios 1.5, 1, 1.333: delta1 = 1/3, delta2 (1.5625) = 1.
  EXPECT_NEAR(m.delta1, 1.0 / 3.0, 1e-9);
  EXPECT_NEAR(m.delta2, 1.0, 1e-9);
}

TEST(DepthMetrics, MillimetreUnitsAndRange) {
  const auto gt = torch::tensor({0.1f, 2.0f, 6.0f});
  const auto pred = torch::tensor({5.0f, 2.001f, 1.0f});
  MetricOptions o;
  o.units = "mm";
  o.depth_min_m = 0.2;  // VOID range: 0.1 and 6.0 are excluded
  o.depth_max_m = 5.0;
  const DepthMetrics m = ComputeDepthMetrics(pred, gt, o);
  EXPECT_EQ(m.valid_pixels, 1);
  EXPECT_NEAR(m.mae, 1.0, 1e-3);  // 1 mm
  // 1/km; 2.001 m is stored as float32, so compare at float precision of the difference.
  EXPECT_NEAR(m.imae, std::abs(1 / 2.001 - 1 / 2.0) * 1000.0, 1e-4);
}

TEST(DepthMetrics, AveragedOverImagesNotPixels) {
  MetricAccumulator acc;
  MetricOptions o;
  acc.Add(ComputeDepthMetrics(torch::tensor({2.0f}), torch::tensor({1.0f}), o));                   // MAE 1, 1 px
  acc.Add(ComputeDepthMetrics(torch::tensor({1.0f, 1.0f, 1.0f}), torch::tensor({1.0f, 1.0f, 1.0f}), o));  // MAE 0
  acc.Add(ComputeDepthMetrics(torch::tensor({1.0f}), torch::tensor({0.0f}), o));                   // no valid GT
  EXPECT_EQ(acc.frames(), 2);
  EXPECT_NEAR(acc.Mean().mae, 0.5, 1e-12);
}

TEST(DepthMetrics, PooledOverPixelsWeighsEachImageByItsPixels) {
  MetricAccumulator pooled(MetricAccumulator::Pooling::kPooledOverPixels);
  MetricOptions o;
  pooled.Add(ComputeDepthMetrics(torch::tensor({2.0f}), torch::tensor({1.0f}), o));                   // |e| 1, 1 px
  pooled.Add(ComputeDepthMetrics(torch::tensor({1.0f, 1.0f, 1.0f}), torch::tensor({1.0f, 1.0f, 1.0f}), o));  // 0, 3 px
  pooled.Add(ComputeDepthMetrics(torch::tensor({1.0f}), torch::tensor({0.0f}), o));                   // no valid GT
  EXPECT_EQ(pooled.frames(), 2);
  EXPECT_NEAR(pooled.Mean().mae, 0.25, 1e-12) << "1 m over 4 pixels, not the mean of 1 and 0";
  EXPECT_NEAR(pooled.Mean().rmse, 0.5, 1e-12) << "sqrt(1 m^2 / 4 pixels)";
  EXPECT_EQ(pooled.Mean().valid_pixels, 4);
}

// The accumulator loops over the one list of metrics: every field is averaged (RMSEs pooled as root mean
// squares), and the list is in DepthMetric order with distinct keys.
TEST(DepthMetrics, EveryFieldOfTheListIsAccumulated) {
  DepthMetrics a, b;
  a.valid_pixels = 1;
  b.valid_pixels = 3;
  std::set<std::string> keys;
  for (size_t i = 0; i < std::size(kDepthMetricFields); ++i) {
    const DepthMetricField& f = kDepthMetricFields[i];
    EXPECT_EQ(static_cast<size_t>(f.metric), i) << f.key;
    EXPECT_EQ(&FieldOf(f.metric), &f);
    EXPECT_TRUE(keys.insert(f.key).second) << f.key;
    a.*f.value = 1.0 + static_cast<double>(i);
    b.*f.value = 3.0 * (1.0 + static_cast<double>(i));
  }
  MetricAccumulator over_images, pooled(MetricAccumulator::Pooling::kPooledOverPixels);
  for (const DepthMetrics& m : {a, b}) {
    over_images.Add(m);
    pooled.Add(m);
  }
  for (const DepthMetricField& f : kDepthMetricFields) {
    const double x = a.*f.value, y = b.*f.value;
    EXPECT_DOUBLE_EQ(over_images.Mean().*f.value, 0.5 * (x + y)) << f.key;
    const double pooled_mean = f.root_mean_square ? std::sqrt((x * x + 3 * y * y) / 4) : (x + 3 * y) / 4;
    EXPECT_DOUBLE_EQ(pooled.Mean().*f.value, pooled_mean) << f.key;
  }
}

TEST(DepthMetrics, ZeroPredictionIsFiniteAndNaNIsAnError) {
  MetricOptions o;
  const auto m = ComputeDepthMetrics(torch::tensor({0.0f}), torch::tensor({1.0f}), o);
  EXPECT_TRUE(std::isfinite(m.imae));
  EXPECT_THROW(ComputeDepthMetrics(torch::tensor({NAN}), torch::tensor({1.0f}), o), Error);
  EXPECT_THROW(ComputeDepthMetrics(torch::tensor({1.0f, 2.0f}), torch::tensor({1.0f}), o), Error);
}

TEST(DepthMetrics, DistanceBandsScoreEachBandOnItsOwnWithinTheRange) {
  // GT 5, 15, 25, 50, 95 m; errors 1, 2, 3, 4, 5 m.
  const auto gt = torch::tensor({5.0f, 15.0f, 25.0f, 50.0f, 95.0f});
  const auto pred = torch::tensor({6.0f, 17.0f, 28.0f, 54.0f, 100.0f});
  MetricOptions o;
  o.units = "mm";
  o.depth_max_m = 1e6;
  o.distance_bands_m = {0, 20, 40, 80};
  const std::vector<DepthMetrics> bands = ComputeBandMetrics(pred, gt, o);
  ASSERT_EQ(bands.size(), 3u);
  EXPECT_EQ(bands[0].valid_pixels, 2);
  EXPECT_NEAR(bands[0].mae, 1500.0, 1e-6);
  EXPECT_NEAR(bands[1].mae, 3000.0, 1e-6);
  EXPECT_NEAR(bands[2].mae, 4000.0, 1e-6);
  EXPECT_NEAR(bands[1].imae, (1 / 25.0 - 1 / 28.0) * 1000.0, 1e-5);
  // The evaluated range still applies inside a band; a band outside it scores nothing.
  o.depth_max_m = 30.0;
  const std::vector<DepthMetrics> capped = ComputeBandMetrics(pred, gt, o);
  EXPECT_EQ(capped[1].valid_pixels, 1);
  EXPECT_EQ(capped[2].valid_pixels, 0);
  o.distance_bands_m.clear();
  EXPECT_TRUE(ComputeBandMetrics(pred, gt, o).empty());

  EXPECT_EQ(ReadOptions<MetricOptions>(LoadConfig("", {"eval.distance_bands_m=[0, 20, 40, 80]"})).distance_bands_m,
            (std::vector<double>{0, 20, 40, 80}));
  testing::ExpectErrorContaining([] { ReadOptions<MetricOptions>(LoadConfig("", {"eval.distance_bands_m=[0, 40, 20]"})); },
                                 {"eval.distance_bands_m", "ascend"});
  testing::ExpectErrorContaining([] { ReadOptions<MetricOptions>(LoadConfig("", {"eval.distance_bands_m=[5]"})); },
                                 {"eval.distance_bands_m", "two edges"});
}

TEST(MetricOptions, AutoUnitsFollowTheDataset) {
  EXPECT_EQ(ReadOptions<MetricOptions>(LoadConfig("", {"data.name=void"})).units, "mm");
  EXPECT_EQ(ReadOptions<MetricOptions>(LoadConfig("", {"data.name=kitti"})).units, "mm");
  EXPECT_EQ(ReadOptions<MetricOptions>(LoadConfig("", {"data.name=scannet"})).units, "m");
  EXPECT_EQ(ReadOptions<MetricOptions>(LoadConfig("", {"data.name=void", "eval.units=m"})).units, "m");
}

}  // namespace
}  // namespace rayfusion

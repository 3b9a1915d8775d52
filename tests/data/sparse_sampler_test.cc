#include "data/sparse_sampler.h"

#include <set>
#include <thread>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "data/synthetic_generator.h"
#include "support/reader_test_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

// A rendered synthetic frame (exact depth everywhere) with the left 10 columns marked invalid.
Frame RenderedFrame(int64_t index, int width = 80, int height = 60) {
  SyntheticOptions options;
  options.width_px = width;
  options.height_px = height;
  options.frames_per_sequence = 4;
  const SyntheticScene scene = MakeSyntheticScene(options, Split::kTrain, 0);
  Frame f;
  f.sequence_id = scene.id;
  f.frame_id = std::to_string(index);
  f.index = index;
  f.K = SyntheticIntrinsics(options);
  f.cam_to_world = scene.cam_to_world[index];
  RenderSyntheticFrame(scene, f.K, f.cam_to_world, width, height, &f.rgb, &f.gt_depth_m);
  f.gt_depth_m(cv::Rect(0, 0, 10, height)).setTo(0.0f);
  f.sparse_depth_m = cv::Mat::zeros(height, width, CV_32F);
  return f;
}

int CountSamples(const Frame& f) { return cv::countNonZero(f.sparse_depth_m); }

// Every sample is a valid GT pixel with exactly the GT value.
void ExpectSamplesFromValidGt(const Frame& f) {
  for (int v = 0; v < f.sparse_depth_m.rows; ++v)
    for (int u = 0; u < f.sparse_depth_m.cols; ++u) {
      const float s = f.sparse_depth_m.at<float>(v, u);
      if (s == 0.0f) continue;
      ASSERT_GT(f.gt_depth_m.at<float>(v, u), 0.0f) << "sample on an invalid pixel at " << u << "," << v;
      ASSERT_EQ(s, f.gt_depth_m.at<float>(v, u));
    }
}

bool SameMap(const cv::Mat& a, const cv::Mat& b) { return cv::countNonZero(a != b) == 0; }

SparseSampler Sampler(SparsePolicy policy) {
  SparseSamplerOptions o;
  o.policy = policy;
  o.num_points = 300;
  o.density_percent = 5.0;
  o.num_lines = 8;
  o.line_keep_fraction = 0.5;
  return SparseSampler(o);
}

TEST(SparseSampler, RandomPointsTakesExactlyNValidPixels) {
  Frame f = RenderedFrame(0);
  Sampler(SparsePolicy::kRandomPoints).Apply(f, 1);
  EXPECT_EQ(CountSamples(f), 300);
  ExpectSamplesFromValidGt(f);
}

TEST(SparseSampler, RandomPointsTakesAllWhenFewerValid) {
  Frame f = RenderedFrame(0);
  f.gt_depth_m.setTo(0.0f);
  for (int i = 0; i < 17; ++i) f.gt_depth_m.at<float>(i, 2 * i) = 1.0f + i;
  Sampler(SparsePolicy::kRandomPoints).Apply(f, 1);
  EXPECT_EQ(CountSamples(f), 17);
  ExpectSamplesFromValidGt(f);
}

TEST(SparseSampler, DensityKeepsThePercentageOfValidPixels) {
  Frame f = RenderedFrame(1);
  const int valid = cv::countNonZero(f.gt_depth_m > 0);
  Sampler(SparsePolicy::kDensity).Apply(f, 3);
  EXPECT_EQ(CountSamples(f), static_cast<int>(std::llround(valid * 0.05)));
  ExpectSamplesFromValidGt(f);
}

TEST(SparseSampler, ScanlinesSampleFewRowsWithTheKeepFraction) {
  Frame f = RenderedFrame(2);
  Sampler(SparsePolicy::kScanlines).Apply(f, 5);
  ExpectSamplesFromValidGt(f);
  std::set<int> rows;
  int expected = 0;
  for (int v = 0; v < f.sparse_depth_m.rows; ++v) {
    const int n = cv::countNonZero(f.sparse_depth_m.row(v));
    if (n == 0) continue;
    rows.insert(v);
    expected += static_cast<int>(std::llround(cv::countNonZero(f.gt_depth_m.row(v) > 0) * 0.5));
    EXPECT_EQ(n, std::llround(cv::countNonZero(f.gt_depth_m.row(v) > 0) * 0.5)) << "row " << v;
  }
  EXPECT_EQ(rows.size(), 8u);
  EXPECT_EQ(CountSamples(f), expected);
  // Evenly spread: consecutive beams 60 / 8 = 7.5 rows apart.
  int previous = -100;
  for (int v : rows) {
    if (previous >= 0) {
      EXPECT_GE(v - previous, 6);
      EXPECT_LE(v - previous, 9);
    }
    previous = v;
  }
}

TEST(SparseSampler, ReproducibleFromSeedAndDifferentAcrossFramesAndSeeds) {
  for (SparsePolicy policy : {SparsePolicy::kRandomPoints, SparsePolicy::kDensity, SparsePolicy::kScanlines}) {
    SCOPED_TRACE(SparsePolicyName(policy));
    const SparseSampler sampler = Sampler(policy);
    Frame a = RenderedFrame(0), b = RenderedFrame(0), c = RenderedFrame(0), d = RenderedFrame(1);
    sampler.Apply(a, 11);
    sampler.Apply(b, 11);
    sampler.Apply(c, 12);
    sampler.Apply(d, 11);
    EXPECT_TRUE(SameMap(a.sparse_depth_m, b.sparse_depth_m));
    EXPECT_FALSE(SameMap(a.sparse_depth_m > 0, c.sparse_depth_m > 0));
    EXPECT_FALSE(SameMap(a.sparse_depth_m > 0, d.sparse_depth_m > 0));
    // Same frame index, other sequence: other samples.
    Frame e = RenderedFrame(0);
    e.sequence_id = "another_sequence";
    sampler.Apply(e, 11);
    EXPECT_FALSE(SameMap(a.sparse_depth_m > 0, e.sparse_depth_m > 0));
  }
}

TEST(SparseSampler, SameSamplesInAnyThread) {
  const SparseSampler sampler = Sampler(SparsePolicy::kRandomPoints);
  std::vector<Frame> serial, threaded;
  for (int i = 0; i < 4; ++i) {
    serial.push_back(RenderedFrame(i));
    threaded.push_back(serial.back());
    threaded.back().sparse_depth_m = serial.back().sparse_depth_m.clone();
    sampler.Apply(serial.back(), 99);
  }
  std::vector<std::thread> threads;
  for (int i = 3; i >= 0; --i) threads.emplace_back([&, i] { sampler.Apply(threaded[i], 99); });
  for (auto& t : threads) t.join();
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(SameMap(serial[i].sparse_depth_m, threaded[i].sparse_depth_m)) << i;
}

TEST(SparseSampler, DatasetPolicyKeepsTheFramesOwnMapAndRejectsAnEmptyOne) {
  Frame f = RenderedFrame(0);
  f.sparse_depth_m.at<float>(5, 20) = 2.5f;
  f.gt_depth_m.release();  // `dataset` needs no ground truth
  Sampler(SparsePolicy::kDataset).Apply(f, 1);
  EXPECT_EQ(CountSamples(f), 1);
  EXPECT_EQ(f.sparse_depth_m.at<float>(5, 20), 2.5f);

  f.sparse_depth_m.setTo(0.0f);
  try {
    Sampler(SparsePolicy::kDataset).Apply(f, 1);
    FAIL() << "an all-zero sparse map must be an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(f.sequence_id), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("no sample"), std::string::npos) << e.what();
  }
}

TEST(SparseSampler, GtPoliciesNeedGroundTruth) {
  for (SparsePolicy policy : {SparsePolicy::kRandomPoints, SparsePolicy::kDensity, SparsePolicy::kScanlines}) {
    Frame f = RenderedFrame(0);
    f.gt_depth_m.release();
    try {
      Sampler(policy).Apply(f, 1);
      FAIL() << SparsePolicyName(policy) << " without GT must be an error";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("ground truth"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(f.sequence_id), std::string::npos) << e.what();
    }
    Frame empty = RenderedFrame(0);
    empty.gt_depth_m.setTo(0.0f);
    EXPECT_THROW(Sampler(policy).Apply(empty, 1), Error) << "no valid GT pixel";
  }
}

TEST(SparseSampler, EvalOptionsMayDifferFromTraining) {
  Config cfg = DefaultConfig();
  cfg.Set("data.sparse.policy", std::string("random_points"));
  cfg.Set("data.sparse.num_points", int64_t{500});
  cfg.Set("data.eval_sparse.num_points", int64_t{200});
  const SparseSamplerOptions train = SparseSamplerOptions::FromConfig(cfg, false);
  const SparseSamplerOptions same = SparseSamplerOptions::FromConfig(cfg, true);
  EXPECT_EQ(train.num_points, 500);
  EXPECT_EQ(same.policy, SparsePolicy::kRandomPoints);
  EXPECT_EQ(same.num_points, 500) << "policy 'same' copies the training options";

  cfg.Set("data.eval_sparse.policy", std::string("random_points"));
  EXPECT_EQ(SparseSamplerOptions::FromConfig(cfg, true).num_points, 200);
  cfg.Set("data.eval_sparse.policy", std::string("density"));
  cfg.Set("data.eval_sparse.density_percent", 2.0);
  const SparseSamplerOptions eval = SparseSamplerOptions::FromConfig(cfg, true);
  EXPECT_EQ(eval.policy, SparsePolicy::kDensity);
  EXPECT_DOUBLE_EQ(eval.density_percent, 2.0);
  EXPECT_EQ(SparseSamplerOptions::FromConfig(cfg, false).policy, SparsePolicy::kRandomPoints);

  Frame f = RenderedFrame(0);
  const int valid = cv::countNonZero(f.gt_depth_m > 0);
  SparseSampler(eval).Apply(f, 1);
  EXPECT_EQ(CountSamples(f), static_cast<int>(std::llround(valid * 0.02)));
}

TEST(SparseSampler, KeypointsSitOnImageCornersWithValidGtApartByTheMinimumDistance) {
  // A chequerboard of 8 px squares: its corners are the only corners of the image.
  Frame f = RenderedFrame(0, 96, 72);
  f.rgb.setTo(cv::Scalar(40, 40, 40));
  for (int v = 0; v < 72; ++v)
    for (int u = 0; u < 96; ++u)
      if (((u / 8) + (v / 8)) % 2 == 0) f.rgb.at<cv::Vec3b>(v, u) = cv::Vec3b(220, 220, 220);
  SparseSamplerOptions o;
  o.policy = SparsePolicy::kKeypoints;
  o.num_points = 20;
  o.keypoint_min_distance_px = 6;
  Frame a = f;
  SparseSampler(o).Apply(a, 1);
  EXPECT_EQ(CountSamples(a), 20);
  ExpectSamplesFromValidGt(a);
  std::vector<cv::Point> points;
  cv::findNonZero(a.sparse_depth_m > 0, points);
  for (const cv::Point& p : points) {
    // Within a pixel of a square's corner (a multiple of 8, where 4 squares meet), never in the invalid columns.
    const int du = std::min(p.x % 8, 8 - p.x % 8), dv = std::min(p.y % 8, 8 - p.y % 8);
    EXPECT_LE(std::max(du, dv), 1) << p;
    EXPECT_GE(p.x, 10) << "the left 10 columns have no GT";
    for (const cv::Point& q : points)
      if (q != p) {
        EXPECT_GE(cv::norm(p - q), 6.0 - 1e-9) << p << " and " << q;
      }
  }
  // Seeded like the others: the same seed gives the same points, another seed another choice of corners.
  Frame b = f, c = f;
  SparseSampler(o).Apply(b, 1);
  SparseSampler(o).Apply(c, 2);
  EXPECT_TRUE(SameMap(a.sparse_depth_m, b.sparse_depth_m));
  EXPECT_FALSE(SameMap(a.sparse_depth_m, c.sparse_depth_m));
  // A textureless frame has no corner to track.
  Frame flat = f;
  flat.rgb.setTo(cv::Scalar(90, 90, 90));
  testing::ExpectErrorContaining([&] { SparseSampler(o).Apply(flat, 1); }, {"image corners", "valid ground truth"});
  EXPECT_EQ(ParseSparsePolicy("keypoints", "k"), SparsePolicy::kKeypoints);
}

TEST(SparseSampler, KeypointQualityKeepsOnlyTheStrongCornersAndEvalOptionsChooseThePolicy) {
  // Strong corners (contrast 180) on the right half, weak ones (contrast 20) on the left.
  Frame f = RenderedFrame(0, 96, 72);
  for (int v = 0; v < 72; ++v)
    for (int u = 0; u < 96; ++u) {
      const bool light = ((u / 8) + (v / 8)) % 2 == 0;
      const int level = u >= 48 ? (light ? 220 : 40) : (light ? 140 : 120);
      f.rgb.at<cv::Vec3b>(v, u) = cv::Vec3b(level, level, level);
    }
  SparseSamplerOptions o;
  o.policy = SparsePolicy::kKeypoints;
  o.num_points = 200;
  o.keypoint_min_distance_px = 4;
  o.keypoint_quality = 0.001;
  Frame all = f, strong = f;
  SparseSampler(o).Apply(all, 1);
  o.keypoint_quality = 0.2;
  SparseSampler(o).Apply(strong, 1);
  const int left_all = cv::countNonZero(all.sparse_depth_m(cv::Rect(0, 0, 44, 72)));
  const int left_strong = cv::countNonZero(strong.sparse_depth_m(cv::Rect(0, 0, 44, 72)));
  EXPECT_GT(left_all, 0) << "a low threshold keeps the weak corners too";
  EXPECT_EQ(left_strong, 0) << "a threshold of 0.2 of the strongest drops corners of 1/81 their response";
  EXPECT_GT(cv::countNonZero(strong.sparse_depth_m(cv::Rect(52, 0, 44, 72))), 0);
  Config cfg = DefaultConfig();
  cfg.Set("data.eval_sparse.policy", std::string("keypoints"));
  cfg.Set("data.eval_sparse.num_points", int64_t{150});
  cfg.Set("data.sparse.keypoint_min_distance_px", 5.0);
  const SparseSamplerOptions eval = SparseSamplerOptions::FromConfig(cfg, true);
  EXPECT_EQ(eval.policy, SparsePolicy::kKeypoints);
  EXPECT_EQ(eval.num_points, 150);
  EXPECT_DOUBLE_EQ(eval.keypoint_min_distance_px, 5.0) << "the corner shape comes from data.sparse";
  o.keypoint_quality = 0.0;
  EXPECT_THROW(SparseSampler{o}, Error);
}

TEST(SparseSampler, KeepShareThinsAnyPolicyTheDatasetsOwnPointsIncluded) {
  Frame f = RenderedFrame(0);
  f.sparse_depth_m = f.gt_depth_m.clone();  // a dense "sensor" map
  const int own = CountSamples(f);
  SparseSamplerOptions o;
  o.policy = SparsePolicy::kDataset;
  o.keep_share = 0.1;
  Frame a = f;
  SparseSampler(o).Apply(a, 5);
  EXPECT_EQ(CountSamples(a), static_cast<int>(std::llround(own * 0.1)));
  EXPECT_EQ(cv::norm(a.sparse_depth_m, f.sparse_depth_m, cv::NORM_INF, a.sparse_depth_m > 0), 0.0)
      << "the kept samples are the sensor's own, unchanged";
  Frame b = f;
  SparseSampler(o).Apply(b, 5);
  EXPECT_TRUE(SameMap(a.sparse_depth_m, b.sparse_depth_m)) << "seeded";
  o.policy = SparsePolicy::kRandomPoints;
  o.num_points = 300;
  o.keep_share = 0.25;
  Frame r = RenderedFrame(0);
  SparseSampler(o).Apply(r, 5);
  EXPECT_EQ(CountSamples(r), 75);
  o.keep_share = 0.0;
  EXPECT_THROW(SparseSampler{o}, Error);

  // data.eval_sparse.keep_share applies at evaluation whatever the policy, 'same' included; training keeps all.
  Config cfg = DefaultConfig();
  cfg.Set("data.sparse.policy", std::string("dataset"));
  cfg.Set("data.eval_sparse.keep_share", 0.25);
  EXPECT_DOUBLE_EQ(SparseSamplerOptions::FromConfig(cfg, true).keep_share, 0.25);
  EXPECT_EQ(SparseSamplerOptions::FromConfig(cfg, true).policy, SparsePolicy::kDataset);
  EXPECT_DOUBLE_EQ(SparseSamplerOptions::FromConfig(cfg, false).keep_share, 1.0);
  EXPECT_NE(SparseSamplerOptions::FromConfig(cfg, true).ToString().find("keeping 0.25"), std::string::npos);
}

}  // namespace
}  // namespace rayfusion

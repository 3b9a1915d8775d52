#include "data/frame_resize.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/option_binder.h"
#include "geometry/projection.h"
#include "support/reader_test_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

using testing::ExpectErrorContaining;

// One depth sample: row v, column u, metres.
struct Sample {
  int v, u;
  float metres;
};

// A rows x cols float depth map of holes (0) but for `samples`.
cv::Mat DepthWithSamples(int rows, int cols, const std::vector<Sample>& samples) {
  cv::Mat depth(rows, cols, CV_32FC1, cv::Scalar(0));
  for (const Sample& s : samples) depth.at<float>(s.v, s.u) = s.metres;
  return depth;
}

std::set<float> Values(const cv::Mat& m) {
  std::set<float> values;
  for (int v = 0; v < m.rows; ++v)
    for (int u = 0; u < m.cols; ++u) values.insert(m.at<float>(v, u));
  return values;
}

int Samples(const cv::Mat& m) { return cv::countNonZero(m > 0); }

// 8x6 depth with an edge inside a 2x2 block (x = 3: 1 m left, 3 m right), a block whose only valid pixel is
// not its first, and an all-hole block.
TEST(ResizeDenseDepth, HalfKeepsSourceValuesNeverAverages) {
  cv::Mat depth(6, 8, CV_32FC1);
  for (int v = 0; v < 6; ++v)
    for (int u = 0; u < 8; ++u) depth.at<float>(v, u) = u < 3 ? 1.0f : 3.0f;
  // Output pixel (0, 2) covers source rows 4-5, columns 0-1: only (5, 1) is valid.
  depth(cv::Rect(0, 4, 2, 2)).setTo(0);
  depth.at<float>(5, 1) = 2.5f;
  // Output pixel (3, 1) covers rows 2-3, columns 6-7: all holes.
  depth(cv::Rect(6, 2, 2, 2)).setTo(0);

  const cv::Mat out = ResizeDenseDepth(depth, cv::Size(4, 3));
  ASSERT_EQ(out.type(), CV_32FC1);
  ASSERT_EQ(out.size(), cv::Size(4, 3));
  const std::set<float> source = Values(depth);
  for (float value : Values(out)) EXPECT_TRUE(source.count(value)) << value << " m is not a source value";
  EXPECT_FLOAT_EQ(out.at<float>(0, 1), 1.0f) << "the edge block (1 m | 3 m) is not averaged to 2 m";
  EXPECT_FLOAT_EQ(out.at<float>(2, 0), 2.5f) << "a block's one valid pixel gives its value";
  EXPECT_EQ(out.at<float>(1, 3), 0.0f) << "an all-hole block stays a hole";
  EXPECT_FLOAT_EQ(out.at<float>(0, 0), 1.0f);
  EXPECT_FLOAT_EQ(out.at<float>(0, 2), 3.0f);
}

// Factor 1/3: each output pixel's centre is the centre pixel of its 3x3 block, so the nearest valid pixel
// is the centre, else a 4-neighbour (distance 1) before a corner (distance sqrt 2).
TEST(ResizeDenseDepth, ThirdTakesValidPixelNearestToTheCentre) {
  const cv::Mat depth = DepthWithSamples(3, 9,
                                         {// Block 0: centre valid.
                                          {1, 1, 5.0f}, {0, 0, 7.0f},
                                          // Block 1: centre a hole, a corner and an edge neighbour valid: the
                                          // neighbour wins.
                                          {0, 3, 8.0f}, {2, 4, 9.0f},
                                          // Block 2: only a corner.
                                          {2, 8, 4.0f}});
  const cv::Mat out = ResizeDenseDepth(depth, cv::Size(3, 1));
  EXPECT_FLOAT_EQ(out.at<float>(0, 0), 5.0f);
  EXPECT_FLOAT_EQ(out.at<float>(0, 1), 9.0f);
  EXPECT_FLOAT_EQ(out.at<float>(0, 2), 4.0f);
}

// Enlarging by 2: each output pixel takes its nearest source pixel, floor(u / 2); holes stay holes.
TEST(ResizeDenseDepth, DoubleTakesNearestSourcePixel) {
  cv::Mat depth = (cv::Mat_<float>(2, 3) << 1, 0, 3, 4, 5, 6);
  const cv::Mat out = ResizeDenseDepth(depth, cv::Size(6, 4));
  for (int v = 0; v < 4; ++v)
    for (int u = 0; u < 6; ++u) EXPECT_EQ(out.at<float>(v, u), depth.at<float>(v / 2, u / 2)) << u << "," << v;
}

// Two samples in one output pixel: the one nearer its centre (source (2.5, 2.5) for pixel (1, 1)) wins and
// the count drops by exactly that collision; every other sample keeps its value.
TEST(ResizeSparseDepth, HalfKeepsEverySampleButCollisions) {
  const cv::Mat sparse = DepthWithSamples(8, 8,
                                          {{0, 0, 1.0f}, {7, 7, 2.0f}, {0, 7, 3.0f},
                                           {2, 2, 4.0f},    // output (1, 1), distance sqrt(0.5)
                                           {3, 3, 5.0f},    // output (1, 1), distance sqrt(0.5): a tie keeps the first in row order
                                           {4, 5, 6.0f},    // output (2, 2) ...
                                           {5, 4, 7.0f},    // ... both at distance sqrt(0.5): 6 is first in row order
                                           {6, 1, 8.0f},    // output (0, 3), centre (0.5, 6.5)
                                           {7, 0, 9.0f}});  // output (0, 3), same distance; 8 is first
  const cv::Mat out = ResizeSparseDepth(sparse, cv::Size(4, 4));
  EXPECT_EQ(Samples(out), Samples(sparse) - 3);
  EXPECT_FLOAT_EQ(out.at<float>(0, 0), 1.0f);
  EXPECT_FLOAT_EQ(out.at<float>(3, 3), 2.0f);
  EXPECT_FLOAT_EQ(out.at<float>(0, 3), 3.0f);
  EXPECT_FLOAT_EQ(out.at<float>(1, 1), 4.0f);
  EXPECT_FLOAT_EQ(out.at<float>(2, 2), 6.0f);
  EXPECT_FLOAT_EQ(out.at<float>(3, 0), 8.0f);

  // Unequal distances: at 1/3 the centre of output (0, 0) is source (1, 1); (1, 2) is nearer than (0, 0).
  const cv::Mat third = DepthWithSamples(3, 3, {{0, 0, 1.0f}, {2, 1, 2.0f}});
  EXPECT_FLOAT_EQ(ResizeSparseDepth(third, cv::Size(1, 1)).at<float>(0, 0), 2.0f);
}

// Random samples at a strong reduction: every sample lands in the output pixel containing it, the count
// drops only by the collisions, and each output pixel holds the sample nearest to its centre.
TEST(ResizeSparseDepth, RandomSamplesPreservedUpToCollisions) {
  const int w = 101, h = 67;
  const cv::Size out(static_cast<int>(std::lround(w * 0.3)), static_cast<int>(std::lround(h * 0.3)));
  cv::Mat sparse(h, w, CV_32FC1, cv::Scalar(0));
  std::mt19937 rng(3);
  for (int i = 0; i < 200; ++i) sparse.at<float>(rng() % h, rng() % w) = 0.5f + 0.01f * i;
  // Reference: brute force over the samples, in row order, with the same pixel-centre geometry.
  // (x + 0.5) * out / in is computed as written so that an exact pixel boundary stays exact.
  std::map<std::pair<int, int>, std::pair<double, float>> expected;  // (v, u) -> (distance^2, value)
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const float value = sparse.at<float>(y, x);
      if (value <= 0) continue;
      const int u = static_cast<int>(std::floor((x + 0.5) * out.width / w));
      const int v = static_cast<int>(std::floor((y + 0.5) * out.height / h));
      const double cx = (u + 0.5) * w / out.width - 0.5, cy = (v + 0.5) * h / out.height - 0.5;
      const double d2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
      auto it = expected.find({v, u});
      if (it == expected.end() || d2 < it->second.first) expected[{v, u}] = {d2, value};
    }
  const cv::Mat result = ResizeSparseDepth(sparse, out);
  ASSERT_EQ(Samples(result), static_cast<int>(expected.size()));
  EXPECT_LT(expected.size(), static_cast<size_t>(Samples(sparse))) << "the test should include collisions";
  for (const auto& [pixel, best] : expected)
    EXPECT_EQ(result.at<float>(pixel.first, pixel.second), best.second) << pixel.second << "," << pixel.first;
}

// Enlarging: every sample is kept once (no duplication), in the output pixel nearest its mapped centre.
TEST(ResizeSparseDepth, DoubleKeepsEachSampleOnce) {
  const cv::Mat sparse = DepthWithSamples(4, 5, {{0, 0, 1.0f}, {0, 1, 2.0f}, {3, 4, 3.0f}, {2, 2, 4.0f}});
  const cv::Mat out = ResizeSparseDepth(sparse, cv::Size(10, 8));
  EXPECT_EQ(Samples(out), 4);
  // Source centre x maps to 2x + 0.5: the tie goes to pixel 2x + 1.
  EXPECT_FLOAT_EQ(out.at<float>(1, 1), 1.0f);
  EXPECT_FLOAT_EQ(out.at<float>(1, 3), 2.0f);
  EXPECT_FLOAT_EQ(out.at<float>(7, 9), 3.0f);
  EXPECT_FLOAT_EQ(out.at<float>(5, 5), 4.0f);
}

Frame TestFrame(int w, int h, bool with_gt) {
  Frame f;
  f.sequence_id = "seq";
  f.frame_id = "0";
  f.rgb = cv::Mat(h, w, CV_8UC3, cv::Scalar(10, 20, 30));
  f.sparse_depth_m = cv::Mat(h, w, CV_32FC1, cv::Scalar(0));
  f.sparse_depth_m.at<float>(1, 2) = 1.5f;
  if (with_gt) f.gt_depth_m = cv::Mat(h, w, CV_32FC1, cv::Scalar(2.0));
  f.K = {100.0, 90.0, (w - 1) / 2.0 + 1.0, (h - 1) / 2.0 - 2.0};
  return f;
}

TEST(ResizeFrame, KeepsTypesScalesKAndProjectsThroughPixelCentres) {
  Frame f = TestFrame(40, 30, /*with_gt=*/true);
  const Intrinsics K0 = f.K;
  ResizeFrame(f, 20, 15);
  ASSERT_EQ(f.rgb.type(), CV_8UC3);
  ASSERT_EQ(f.sparse_depth_m.type(), CV_32FC1);
  ASSERT_EQ(f.gt_depth_m.type(), CV_32FC1);
  EXPECT_EQ(f.rgb.size(), cv::Size(20, 15));
  EXPECT_EQ(f.sparse_depth_m.size(), cv::Size(20, 15));
  EXPECT_EQ(f.gt_depth_m.size(), cv::Size(20, 15));
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(7, 9), cv::Vec3b(10, 20, 30)) << "INTER_AREA of a constant image";
  EXPECT_EQ(Samples(f.sparse_depth_m), 1);
  EXPECT_EQ(cv::countNonZero(f.gt_depth_m != 2.0f), 0);

  const Intrinsics expected = K0.Resized(40, 30, 20, 15);
  EXPECT_DOUBLE_EQ(f.K.fx_px, expected.fx_px);
  EXPECT_DOUBLE_EQ(f.K.fy_px, expected.fy_px);
  EXPECT_DOUBLE_EQ(f.K.cx_px, expected.cx_px);
  EXPECT_DOUBLE_EQ(f.K.cy_px, expected.cy_px);
  // A 3D point lands at (u + 0.5) s - 0.5 in the resized image.
  const cv::Vec3d X(0.3, -0.2, 2.0);
  double u0, v0, u1, v1;
  ASSERT_TRUE(Project(K0, X, &u0, &v0));
  ASSERT_TRUE(Project(f.K, X, &u1, &v1));
  EXPECT_NEAR(u1, (u0 + 0.5) * 0.5 - 0.5, 1e-12);
  EXPECT_NEAR(v1, (v0 + 0.5) * 0.5 - 0.5, 1e-12);
}

TEST(ResizeFrame, EmptyGtStaysEmptyAndEnlargingKeepsTypes) {
  Frame f = TestFrame(10, 8, /*with_gt=*/false);
  ResizeFrame(f, 25, 16);
  EXPECT_TRUE(f.gt_depth_m.empty());
  EXPECT_EQ(f.rgb.type(), CV_8UC3);
  EXPECT_EQ(f.rgb.size(), cv::Size(25, 16));
  EXPECT_EQ(Samples(f.sparse_depth_m), 1);
}

TEST(ResizeFrame, MismatchedMapsAreAnErrorNamingTheFrame) {
  Frame f = TestFrame(10, 8, true);
  f.gt_depth_m = cv::Mat(4, 5, CV_32FC1, cv::Scalar(1));
  ExpectErrorContaining([&] { ResizeFrame(f, 5, 4); }, {"sequence 'seq'", "ground-truth depth"});
}

// Two sequences of different frame sizes, to check that a factor gives a size per frame.
class TwoSizeDataset : public SequenceDataset {
 public:
  TwoSizeDataset() : infos_{{"small", 1}, {"large", 1}} {}
  std::string Name() const override { return "two_size"; }
  int64_t NumSequences() const override { return 2; }
  const SequenceInfo& Sequence(int64_t s) const override { return infos_[s]; }
  Frame LoadFrame(int64_t s, int64_t) const override { return s == 0 ? TestFrame(40, 30, true) : TestFrame(64, 48, true); }
  std::vector<std::string> Notes() const override { return {"inner note"}; }

 private:
  std::vector<SequenceInfo> infos_;
};

TEST(ResizedDataset, FactorPerFrameSizeTargetSizeAndNotes) {
  ResizeOptions half;
  half.factor = 0.5;
  ResizedDataset by_factor(std::make_unique<TwoSizeDataset>(), half);
  EXPECT_EQ(by_factor.Name(), "two_size");
  EXPECT_EQ(by_factor.NumSequences(), 2);
  EXPECT_EQ(by_factor.Sequence(1).id, "large");
  ASSERT_EQ(by_factor.Notes().size(), 2u);
  EXPECT_EQ(by_factor.Notes()[1], "frames resized at load to round(W*0.5) x round(H*0.5) (data.resize.factor=0.5)");
  EXPECT_EQ(by_factor.LoadFrame(0, 0).rgb.size(), cv::Size(20, 15));
  EXPECT_EQ(by_factor.LoadFrame(1, 0).rgb.size(), cv::Size(32, 24));
  const std::vector<std::string> notes = by_factor.Notes();
  ASSERT_EQ(notes.size(), 2u);
  EXPECT_EQ(notes[0], "inner note");
  EXPECT_EQ(notes[1], "frames resized from 40x30 to 20x15, 64x48 to 32x24 (data.resize.factor=0.5)");

  ResizeOptions target;
  target.width_px = 16;
  target.height_px = 12;
  ResizedDataset to_size(std::make_unique<TwoSizeDataset>(), target);
  for (int64_t s = 0; s < 2; ++s) {
    const Frame f = to_size.LoadFrame(s, 0);
    EXPECT_EQ(f.rgb.size(), cv::Size(16, 12));
    EXPECT_EQ(f.gt_depth_m.size(), cv::Size(16, 12));
  }
  EXPECT_NE(to_size.Notes()[1].find("data.resize.width=16, data.resize.height=12"), std::string::npos) << to_size.Notes()[1];
}

TEST(ResizeOptions, FromConfigAndBadCombinationsNameTheKeys) {
  Config cfg = DefaultConfig();
  EXPECT_FALSE(ReadOptions<ResizeOptions>(cfg).enabled());
  cfg.Set("data.resize.factor", 0.5);
  EXPECT_TRUE(ReadOptions<ResizeOptions>(cfg).enabled());
  EXPECT_EQ(ReadOptions<ResizeOptions>(cfg).OutputSize({540, 360}), cv::Size(270, 180));
  EXPECT_EQ(ReadOptions<ResizeOptions>(cfg).OutputSize({5, 3}), cv::Size(3, 2)) << "round half away from zero";

  // A factor and a target size together.
  cfg.Set("data.resize.height", int64_t{240});
  cfg.Set("data.resize.width", int64_t{320});
  ExpectErrorContaining([&] { ReadOptions<ResizeOptions>(cfg); }, {"data.resize.factor", "data.resize.width"});
  // Only one of height / width.
  Config one = DefaultConfig();
  one.Set("data.resize.height", int64_t{240});
  ExpectErrorContaining([&] { ReadOptions<ResizeOptions>(one); }, {"data.resize.height=240", "data.resize.width"});
  ExpectErrorContaining([&] { BuildDataset(one, Split::kTrain); }, {"data.resize.height", "data.resize.width"});
  // A factor that leaves no pixel.
  ResizeOptions tiny;
  tiny.factor = 0.001;
  ExpectErrorContaining([&] { tiny.OutputSize({100, 100}); }, {"data.resize.factor"});
  // Out of the declared range: the config itself refuses it, naming the key.
  const std::string why = testing::ErrorMessageOf([&] { cfg.Set("data.resize.factor", 0.0); });
  EXPECT_NE(why.find("data.resize.factor"), std::string::npos) << why;
}

// The real HoloLens sample (ScanNet layout, 540x360) through BuildDataset, as every command reads it.
TEST(ResizedDataset, RealScanNetSampleAtHalfSize) {
  RAYFUSION_REQUIRE_SHARED_DATA();
  Config cfg = DefaultConfig();
  cfg.Set("data.name", std::string("scannet"));
  cfg.Set("data.root", (testing::SharedDataDir() / "scannet").string());
  cfg.Set("data.max_frames_per_sequence", int64_t{2});
  const Frame full = BuildDataset(cfg, Split::kTrain)->LoadFrame(0, 0);
  cfg.Set("data.resize.factor", 0.5);
  const auto dataset = BuildDataset(cfg, Split::kTrain);
  EXPECT_EQ(dataset->Name(), "scannet");
  const Frame f = dataset->LoadFrame(0, 0);
  ASSERT_EQ(full.rgb.size(), cv::Size(540, 360));
  EXPECT_EQ(f.rgb.size(), cv::Size(270, 180));
  EXPECT_EQ(f.gt_depth_m.size(), cv::Size(270, 180));
  EXPECT_EQ(f.sparse_depth_m.size(), cv::Size(270, 180));
  EXPECT_EQ(f.rgb.type(), CV_8UC3);
  EXPECT_EQ(f.gt_depth_m.type(), CV_32FC1);
  const Intrinsics expected = full.K.Resized(540, 360, 270, 180);
  EXPECT_DOUBLE_EQ(f.K.fx_px, expected.fx_px);
  EXPECT_DOUBLE_EQ(f.K.cy_px, expected.cy_px);
  // Depth values are source values (no averaging) and the valid fraction stays close to the source's.
  const std::set<float> source = Values(full.gt_depth_m);
  for (float value : Values(f.gt_depth_m)) ASSERT_TRUE(source.count(value)) << value;
  const double full_valid = Samples(full.gt_depth_m) / double(full.gt_depth_m.total());
  const double half_valid = Samples(f.gt_depth_m) / double(f.gt_depth_m.total());
  EXPECT_GE(half_valid, full_valid - 1e-9) << "nearest-valid sampling never adds holes";
  const std::vector<std::string> notes = dataset->Notes();
  ASSERT_FALSE(notes.empty());
  EXPECT_EQ(notes.back(), "frames resized from 540x360 to 270x180 (data.resize.factor=0.5)");
}

}  // namespace
}  // namespace rayfusion

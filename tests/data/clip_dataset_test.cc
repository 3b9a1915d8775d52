#include "data/clip_dataset.h"

#include <algorithm>
#include <set>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "geometry/projection.h"
#include "support/generated_data_test.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

class ClipDatasetTest : public testing::GeneratedDataTest<ClipDatasetTest> {
 public:
  static SyntheticOptions DataOptions() { return testing::SmallSyntheticOptions(/*train=*/2, /*frames=*/6, 96, 72); }

 protected:
  static SparseSampler Points() {
    SparseSamplerOptions o;
    o.num_points = 200;
    return SparseSampler(o);
  }
};

// Clips of `length` frames, randomly cropped to width x height.
ClipOptions Cropped(int64_t length, int width_px, int height_px) {
  ClipOptions o;
  o.length = length;
  o.crop_width_px = width_px;
  o.crop_height_px = height_px;
  return o;
}

// Clips of `length` frames without flips or colour jitter.
ClipOptions Unaugmented(int64_t length) {
  ClipOptions o;
  o.length = length;
  o.hflip = false;
  o.color_jitter = 0;
  return o;
}

TEST_F(ClipDatasetTest, WindowsOverEverySequence) {
  ClipOptions o;
  o.length = 3;
  o.stride = 2;
  ClipDataset clips(dataset(), Points(), o);
  // 6 frames: windows start at 0 and 2 (4 + 3 > 6) in each of the 2 sequences.
  ASSERT_EQ(clips.NumClips(), 4);
  EXPECT_EQ(clips.Clip(0).sequence, 0);
  EXPECT_EQ(clips.Clip(1).first_frame, 2);
  EXPECT_EQ(clips.Clip(2).sequence, 1);
  EXPECT_EQ(clips.Clip(3).first_frame, 2);
  o.stride = 1;
  EXPECT_EQ(ClipDataset(dataset(), Points(), o).NumClips(), 8);
  o.length = 7;
  EXPECT_EQ(ClipDataset(dataset(), Points(), o).NumClips(), 0) << "sequences shorter than a clip give none";
  EXPECT_THROW(ClipDataset(dataset(), Points(), o).Clip(0), Error);
}

TEST_F(ClipDatasetTest, ClipFramesAreConsecutiveWithSparseSamples) {
  ClipOptions o = Unaugmented(3);
  ClipDataset clips(dataset(), Points(), o);
  const std::vector<Frame> frames = clips.LoadClip(1, 4);
  ASSERT_EQ(frames.size(), 3u);
  for (int t = 0; t < 3; ++t) {
    EXPECT_EQ(frames[t].index, 1 + t);
    EXPECT_EQ(cv::countNonZero(frames[t].sparse_depth_m), 200);
  }
  // Reproducible from the seed.
  const std::vector<Frame> again = clips.LoadClip(1, 4);
  EXPECT_EQ(cv::countNonZero(again[0].sparse_depth_m != frames[0].sparse_depth_m), 0);
}

// Median relative error of reprojecting GT depth from frame 0 to frame 2 of an augmented clip.
ReprojectionStats ClipReprojection(const std::vector<Frame>& f) {
  return ReprojectDepth(f[0].gt_depth_m, f[0].K, f[0].cam_to_world, f[2].gt_depth_m, f[2].K, f[2].cam_to_world, 1);
}

TEST_F(ClipDatasetTest, CropAndFlipKeepReprojectionConsistent) {
  ClipOptions o = Cropped(3, 64, 48);
  o.hflip = true;
  o.color_jitter = 0.3;
  ClipDataset clips(dataset(), Points(), o);
  bool seen_flip = false, seen_plain = false;
  for (uint64_t seed = 0; seed < 40 && !(seen_flip && seen_plain); ++seed) {
    const ClipAugmentation a = clips.DrawAugmentation(0, seed, 96, 72);
    if (a.hflip ? seen_flip : seen_plain) continue;
    (a.hflip ? seen_flip : seen_plain) = true;
    SCOPED_TRACE(a.hflip ? "flipped" : "not flipped");
    const std::vector<Frame> f = clips.LoadClip(0, seed);
    for (const Frame& frame : f) {
      EXPECT_EQ(frame.width(), 64);
      EXPECT_EQ(frame.height(), 48);
      EXPECT_EQ(frame.gt_depth_m.cols, 64);
    }
    const ReprojectionStats stats = ClipReprojection(f);
    EXPECT_GT(stats.num_compared, 64 * 48 / 2);
    EXPECT_LT(stats.median_relative_error, 0.002);

    // Control: the same images without the pose mirror are inconsistent, so the check can fail.
    if (a.hflip) {
      std::vector<Frame> wrong = f;
      for (Frame& frame : wrong) frame.cam_to_world = frame.cam_to_world.MirroredX();
      EXPECT_GT(ClipReprojection(wrong).median_relative_error, 0.01);
    }
  }
  EXPECT_TRUE(seen_flip && seen_plain);
}

TEST_F(ClipDatasetTest, AugmentationIsNearestOnDepthAndColourOnly) {
  ClipOptions o = Cropped(2, 50, 40);
  o.color_jitter = 0.5;
  ClipDataset clips(dataset(), Points(), o);
  for (uint64_t seed = 0; seed < 4; ++seed) {
    const ClipAugmentation a = clips.DrawAugmentation(2, seed, 96, 72);
    const std::vector<Frame> f = clips.LoadClip(2, seed);
    Frame raw = dataset().LoadFrame(clips.Clip(2).sequence, clips.Clip(2).first_frame);
    cv::Mat expected = raw.gt_depth_m(cv::Rect(a.crop_x0_px, a.crop_y0_px, 50, 40)).clone();
    if (a.hflip) cv::flip(expected, expected, 1);
    EXPECT_EQ(cv::countNonZero(expected != f[0].gt_depth_m), 0) << "GT is cropped/flipped without interpolation";
    // Sparse samples are GT values (no interpolation).
    cv::Mat mismatch = (f[0].sparse_depth_m > 0) & (f[0].sparse_depth_m != f[0].gt_depth_m);
    EXPECT_EQ(cv::countNonZero(mismatch), 0);
    EXPECT_GT(cv::countNonZero(f[0].sparse_depth_m), 0);
  }
}

TEST_F(ClipDatasetTest, CropLargerThanTheImageIsAnErrorNamingSizes) {
  ClipOptions o;
  o.crop_width_px = 128;
  o.crop_height_px = 48;
  ClipDataset clips(dataset(), Points(), o);
  try {
    clips.LoadClip(0, 0);
    FAIL() << "crop larger than the image must fail";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("128x48"), std::string::npos) << what;
    EXPECT_NE(what.find("96x72"), std::string::npos) << what;
  }
  o.crop_height_px = 0;
  EXPECT_THROW(ClipDataset(dataset(), Points(), o), Error) << "crop needs both sides";
}

TEST_F(ClipDatasetTest, EvalFramesAreUnaugmentedWithEvalSparsity) {
  Config cfg = DefaultConfig();
  cfg.Set("data.eval_sparse.policy", std::string("random_points"));
  cfg.Set("data.eval_sparse.num_points", int64_t{50});
  const SparseSampler eval(SparseSamplerOptions::FromConfig(cfg, true));
  const Frame f = LoadEvalFrame(dataset(), 1, 3, eval, 0);
  const Frame raw = dataset().LoadFrame(1, 3);
  EXPECT_EQ(f.width(), 96);
  EXPECT_EQ(cv::countNonZero(f.sparse_depth_m), 50);
  EXPECT_EQ(cv::norm(f.rgb, raw.rgb, cv::NORM_INF), 0.0);
  EXPECT_EQ(f.K.cx_px, raw.K.cx_px);
}

TEST_F(ClipDatasetTest, FusedSparseThinningLeavesTheFirstFrameAndThinsTheOthers) {
  ClipOptions o = Unaugmented(3);
  o.fused_sparse_drop = 1.0;  // every fused frame thinned
  o.fused_sparse_keep = 0.25;
  ClipDataset clips(dataset(), Points(), o);
  const std::vector<Frame> frames = clips.LoadClip(1, 4);
  EXPECT_EQ(cv::countNonZero(frames[0].sparse_depth_m), 200) << "the first frame runs single-view: untouched";
  for (int t = 1; t < 3; ++t) {
    const int kept = cv::countNonZero(frames[t].sparse_depth_m);
    EXPECT_GT(kept, 20) << "frame " << t;
    EXPECT_LT(kept, 90) << "frame " << t << ": about a quarter of 200";
  }
  // The kept samples are the sampler's own (a subset, values unchanged), and the draw is reproducible.
  o.fused_sparse_drop = 0.0;
  const std::vector<Frame> full = ClipDataset(dataset(), Points(), o).LoadClip(1, 4);
  const cv::Mat kept = frames[1].sparse_depth_m > 0;
  EXPECT_EQ(cv::countNonZero(kept & (full[1].sparse_depth_m <= 0)), 0);
  EXPECT_EQ(cv::norm(frames[1].sparse_depth_m, full[1].sparse_depth_m, cv::NORM_INF, kept), 0.0);
  const std::vector<Frame> again = clips.LoadClip(1, 4);
  EXPECT_EQ(cv::countNonZero(again[2].sparse_depth_m != frames[2].sparse_depth_m), 0);
}

TEST_F(ClipDatasetTest, BottomCropsKeepTheLastRows) {
  ClipOptions o = Cropped(2, 40, 32);
  o.crop_bottom = true;
  ClipDataset clips(dataset(), Points(), o);
  std::set<int> x0;
  for (int64_t c = 0; c < clips.NumClips(); ++c) {
    const ClipAugmentation a = clips.DrawAugmentation(c, 3, 96, 72);
    EXPECT_EQ(a.crop_y0_px, 72 - 32);
    x0.insert(a.crop_x0_px);
  }
  EXPECT_GT(x0.size(), 1u) << "columns stay random";
  const std::vector<Frame> frames = clips.LoadClip(0, 3);
  const Frame raw = dataset().LoadFrame(0, 0);
  EXPECT_DOUBLE_EQ(frames[0].K.cy_px, raw.K.cy_px - 40);
  o.crop_bottom = false;
  std::set<int> y0;
  ClipDataset random_rows(dataset(), Points(), o);
  for (int64_t c = 0; c < random_rows.NumClips(); ++c) y0.insert(random_rows.DrawAugmentation(c, 3, 96, 72).crop_y0_px);
  EXPECT_GT(y0.size(), 1u);
  Config cfg = DefaultConfig();
  cfg.Set("data.augment.crop_rows", std::string("bottom"));
  EXPECT_TRUE(ReadOptions<ClipOptions>(cfg).crop_bottom);
}

TEST_F(ClipDatasetTest, DensityAugmentationThinsWholeClipsByOneLogUniformShare) {
  ClipOptions o = Unaugmented(3);
  o.stride = 1;
  o.sparse_density_min = 0.1;
  o.sparse_density_prob = 1.0;
  ClipDataset clips(dataset(), Points(), o);
  o.sparse_density_min = 1.0;
  ClipDataset full(dataset(), Points(), o);
  std::vector<double> shares;
  for (uint64_t seed = 1; seed <= 6; ++seed)
    for (int64_t c = 0; c < clips.NumClips(); ++c) {
      const std::vector<Frame> thinned = clips.LoadClip(c, seed);
      const std::vector<Frame> all = full.LoadClip(c, seed);
      const double share = cv::countNonZero(thinned[0].sparse_depth_m) / 200.0;
      EXPECT_GE(share, 0.1 - 0.01);
      EXPECT_LE(share, 1.0);
      for (size_t t = 0; t < thinned.size(); ++t) {
        // One share for the clip (each frame rounds it on its own 200 samples), a subset of the sampler's own.
        EXPECT_NEAR(cv::countNonZero(thinned[t].sparse_depth_m) / 200.0, share, 0.006) << "frame " << t;
        const cv::Mat kept = thinned[t].sparse_depth_m > 0;
        EXPECT_EQ(cv::norm(thinned[t].sparse_depth_m, all[t].sparse_depth_m, cv::NORM_INF, kept), 0.0);
      }
      shares.push_back(share);
    }
  // Log-uniform on [0.1, 1]: about half of the clips below sqrt(0.1) = 0.32, and both ends reached.
  const auto below = std::count_if(shares.begin(), shares.end(), [](double s) { return s < 0.316; });
  EXPECT_GT(below, static_cast<long>(shares.size() / 4));
  EXPECT_LT(below, static_cast<long>(3 * shares.size() / 4));
  EXPECT_LT(*std::min_element(shares.begin(), shares.end()), 0.2);
  EXPECT_GT(*std::max_element(shares.begin(), shares.end()), 0.6);
  // Reproducible; probability 0 leaves every clip whole.
  EXPECT_EQ(cv::countNonZero(clips.LoadClip(2, 4)[1].sparse_depth_m != clips.LoadClip(2, 4)[1].sparse_depth_m), 0);
  o.sparse_density_min = 0.1;
  o.sparse_density_prob = 0.0;
  EXPECT_EQ(cv::countNonZero(ClipDataset(dataset(), Points(), o).LoadClip(2, 4)[1].sparse_depth_m), 200);
  o.sparse_density_min = 0.0;
  EXPECT_THROW(ClipDataset(dataset(), Points(), o), Error);
}

TEST(KeepShareOfValidPixels, KeepsTheShareAndNeverEmptiesAFrame) {
  const cv::Mat sparse(100, 100, CV_32F, cv::Scalar(2.5f));
  SplitMix64 rng(7);
  const cv::Mat kept = KeepShareOfValidPixels(sparse, 0.2, rng);
  EXPECT_NEAR(static_cast<double>(cv::countNonZero(kept)), 2000.0, 200.0);
  EXPECT_EQ(cv::norm(kept, sparse, cv::NORM_INF, kept > 0), 0.0) << "kept samples keep their values";
  cv::Mat one(10, 10, CV_32F, cv::Scalar(0.0f));
  one.at<float>(3, 4) = 1.5f;
  for (int i = 0; i < 20; ++i) {
    SplitMix64 r(static_cast<uint64_t>(i));
    const cv::Mat k = KeepShareOfValidPixels(one, 1e-6, r);
    ASSERT_EQ(cv::countNonZero(k), 1);
    ASSERT_EQ(k.at<float>(3, 4), 1.5f);
  }
  const cv::Mat wrong(4, 4, CV_16U);
  EXPECT_THROW(KeepShareOfValidPixels(wrong, 0.5, rng), Error);
}

TEST(ClipOptions, FromConfig) {
  Config cfg = DefaultConfig();
  cfg.Set("data.clip.length", int64_t{5});
  cfg.Set("data.augment.crop_height", int64_t{32});
  cfg.Set("data.augment.crop_width", int64_t{40});
  cfg.Set("data.augment.hflip", false);
  cfg.Set("data.augment.fused_sparse_drop", 0.5);
  const ClipOptions o = ReadOptions<ClipOptions>(cfg);
  EXPECT_DOUBLE_EQ(o.fused_sparse_drop, 0.5);
  EXPECT_DOUBLE_EQ(o.fused_sparse_keep, 0.2);
  EXPECT_EQ(o.length, 5);
  EXPECT_EQ(o.crop_height_px, 32);
  EXPECT_EQ(o.crop_width_px, 40);
  EXPECT_FALSE(o.hflip);
}

}  // namespace
}  // namespace rayfusion

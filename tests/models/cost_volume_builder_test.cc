#include "models/cost_volume_builder.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "models/kernels/kernel_path.h"
#include "support/kernel_paths_test_util.h"

namespace rayfusion {
namespace {

TEST(SparseVolume, SampleLandsOnItsPlaneWithResidualIncludingPlaneZero) {
  const DepthPlanes planes(0.0, 15.0, 16);  // step 1 m
  torch::Tensor sparse = torch::zeros({1, 1, 8, 8});
  sparse[0][0][1][2] = 3.25;  // plane 3, residual +0.25
  sparse[0][0][5][6] = 0.2;   // plane 0 (kept, unlike CostDCNet), residual +0.2
  sparse[0][0][7][7] = 40.0;  // beyond d_max: plane 15, residual clamped to 0.5
  auto [occ, res] = SparseOccupancyResidual(sparse, planes);
  EXPECT_EQ(occ.sum().item<float>(), 3.0f);
  EXPECT_EQ(occ[0][3][1][2].item<float>(), 1.0f);
  EXPECT_NEAR(res[0][3][1][2].item<float>(), 0.25f, 1e-6);
  EXPECT_EQ(occ[0][0][5][6].item<float>(), 1.0f);
  EXPECT_NEAR(res[0][0][5][6].item<float>(), 0.2f, 1e-6);
  EXPECT_EQ(occ[0][15][7][7].item<float>(), 1.0f);
  EXPECT_NEAR(res[0][15][7][7].item<float>(), 0.5f, 1e-6);
}

TEST(SparseVolume, UnshufflePutsEachBlockPixelInItsOwnChannel) {
  const DepthPlanes planes(0.0, 15.0, 16);
  torch::Tensor sparse = torch::zeros({1, 1, 8, 12});
  sparse[0][0][5][6] = 7.0;  // block (1, 1), in-block pixel (1, 2) -> channel 1*4+2 = 6, plane 7
  const torch::Tensor v = SparseVolumeQuarter(sparse, planes, "unshuffle");
  ASSERT_EQ(v.sizes(), (std::vector<int64_t>{1, 32, 16, 2, 3}));
  EXPECT_EQ(v.sum().item<float>(), 1.0f);
  EXPECT_EQ(v[0][6][7][1][1].item<float>(), 1.0f);
  const torch::Tensor p = SparseVolumeQuarter(sparse, planes, "pool");
  ASSERT_EQ(p.sizes(), (std::vector<int64_t>{1, 2, 16, 2, 3}));
  EXPECT_EQ(p[0][0][7][1][1].item<float>(), 1.0f);
  EXPECT_THROW(SparseVolumeQuarter(torch::zeros({1, 1, 6, 8}), planes, "unshuffle"), Error);
}

// The sparse volume kernel (kernels/sparse_volume.h, used with or without gradients) against the torch
// ops, for two batches, samples below d_min and beyond d_max, and NaN / negative entries (no sample).
TEST(SparseVolume, KernelMatchesTheTorchOps) {
  const DepthPlanes planes(0.5, 8.0, 16);
  torch::Tensor sparse = kernels::test::SparseDepthAroundThePlanes();
  sparse[1][0][4][4] = std::numeric_limits<float>::quiet_NaN();
  torch::Tensor reference;
  {
    kernels::CpuTrainingKernelsGuard torch_ops(false);  // gradients on, kernels off: the torch ops
    // (The torch ops turn a NaN sample into NaN residuals on every plane, 0 * NaN; the kernel skips it.)
    reference = SparseVolumeQuarter(torch::nan_to_num(sparse, 0.0), planes, "unshuffle");
  }
  torch::Tensor kernel, inference;
  kernel = SparseVolumeQuarter(sparse, planes, "unshuffle");
  {
    torch::NoGradGuard no_grad;
    inference = SparseVolumeQuarter(sparse, planes, "unshuffle");
  }
  ASSERT_EQ(kernel.sizes(), reference.sizes());
  EXPECT_EQ(reference.narrow(1, 0, 16).sum().item<float>(), static_cast<float>((sparse > 0).sum().item<int64_t>()));
  EXPECT_TRUE(torch::equal(kernel.narrow(1, 0, 16), reference.narrow(1, 0, 16)));
  EXPECT_LT((kernel - reference).abs().max().item<float>(), 1e-6f);
  EXPECT_TRUE(torch::equal(inference, kernel));
  EXPECT_FLOAT_EQ(kernel[1][16 + 15][15][5][4].item<float>(), 0.5f);
  EXPECT_TRUE(kernel.is_contiguous(at::MemoryFormat::ChannelsLast3d));  // the U-Net's layout, no copy there
}

TEST(CostVolumeBuilder, ShapesForBothSparseModes) {
  const Config cfg = DefaultConfig();
  const DepthPlanes planes = DepthPlanes::FromConfig(cfg);
  for (const std::string mode : {"unshuffle", "pool"}) {
    CostVolumeOptions options = ReadOptions<CostVolumeOptions>(cfg);
    options.sparse_downsample = mode;
    CostVolumeBuilder builder(options, planes);
    const torch::Tensor v = builder->forward(torch::rand({2, 3, 32, 48}), torch::rand({2, 1, 32, 48}) * 5);
    EXPECT_EQ(v.sizes(), (std::vector<int64_t>{2, options.out_channels, 16, 8, 12})) << mode;
    EXPECT_TRUE(torch::isfinite(v).all().item<bool>());
  }
}

TEST(CostVolumeBuilder, PlaneDepthChannelTellsTheUNetWhichPlaneAVoxelIsOn) {
  const Config cfg = DefaultConfig();
  const DepthPlanes planes = DepthPlanes::FromConfig(cfg);
  CostVolumeOptions options = ReadOptions<CostVolumeOptions>(cfg);
  auto first_conv_inputs = [](CostVolumeBuilder& b) {
    for (const auto& p : b->named_parameters())
      if (p.key().rfind("unet.", 0) == 0 && p.value().dim() == 5) return p.value().size(1);
    return int64_t{-1};
  };
  CostVolumeBuilder plain(options, planes);
  options.plane_depth_channel = true;
  torch::manual_seed(1);
  CostVolumeBuilder with_planes(options, planes);
  EXPECT_EQ(first_conv_inputs(with_planes), first_conv_inputs(plain) + 1);
  // Without sparse samples, the planes' depths reach the output only through the plane channel: the same
  // weights on planes over another range give another volume with it, the same volume without it.
  const DepthPlanes farther(planes.depth_min_m(), 2.0 * planes.depth_max_m(), planes.size());
  const torch::Tensor rgb = torch::rand({1, 3, 32, 48}), none = torch::zeros({1, 1, 32, 48});
  for (const bool with_channel : {false, true}) {
    options.plane_depth_channel = with_channel;
    torch::manual_seed(1);
    CostVolumeBuilder near_planes(options, planes);
    torch::manual_seed(1);
    CostVolumeBuilder far_planes(options, farther);
    near_planes->eval();
    far_planes->eval();
    const torch::Tensor a = near_planes->forward(rgb, none), b = far_planes->forward(rgb, none);
    EXPECT_EQ(a.sizes(), (std::vector<int64_t>{1, options.out_channels, 16, 8, 12}));
    const float difference = (a - b).abs().max().item<float>();
    if (with_channel) EXPECT_GT(difference, 1e-4);
    else EXPECT_EQ(difference, 0.0f);
  }
  Config c = DefaultConfig();
  c.Set("model.cost_volume.plane_depth_channel", true);
  EXPECT_TRUE(ReadOptions<CostVolumeOptions>(c).plane_depth_channel);
}

TEST(SparseFill, MeanOfTheSamplesInEachWindowAndWhetherItHoldsOne) {
  torch::Tensor sparse = torch::zeros({1, 1, 16, 20});
  sparse[0][0][4][5] = 2.0;
  sparse[0][0][4][7] = 4.0;  // 2 px right of the first
  const torch::Tensor fill = SparseFillChannels(sparse, {3, 9});
  ASSERT_EQ(fill.sizes(), (std::vector<int64_t>{1, 4, 16, 20}));
  auto at = [&](int64_t c, int64_t y, int64_t x) { return fill[0][c][y][x].item<float>(); };
  // 3x3: (4, 6) sees both samples, (3, 4) only the first, (10, 10) none.
  EXPECT_NEAR(at(0, 4, 6), 3.0f, 1e-5);
  EXPECT_EQ(at(1, 4, 6), 1.0f);
  EXPECT_NEAR(at(0, 3, 4), 2.0f, 1e-5);
  EXPECT_EQ(at(1, 3, 4), 1.0f);
  EXPECT_EQ(at(0, 10, 10), 0.0f);
  EXPECT_EQ(at(1, 10, 10), 0.0f);
  // 9x9: (8, 3) is 4 rows below and 2 left of the first, 4 left of the second: both within the window;
  // (4, 12) is 5 right of the second: outside.
  EXPECT_NEAR(at(2, 8, 3), 3.0f, 1e-5);
  EXPECT_EQ(at(3, 8, 3), 1.0f);
  EXPECT_EQ(at(3, 4, 12), 0.0f);
  EXPECT_EQ(at(2, 4, 12), 0.0f);
  // Every pixel either holds a mean between the samples or nothing.
  const torch::Tensor d = fill.narrow(1, 0, 1), flag = fill.narrow(1, 1, 1);
  EXPECT_TRUE(((d == 0) == (flag == 0)).all().item<bool>());
  EXPECT_TRUE(((d == 0) | ((d >= 2.0 - 1e-5) & (d <= 4.0 + 1e-5))).all().item<bool>());
  EXPECT_THROW(SparseFillChannels(sparse, {4}), Error);

  // Against a direct loop over every window, random samples, windows up to larger than the image.
  torch::manual_seed(4);
  const torch::Tensor random = torch::where(torch::rand({2, 1, 11, 13}) < 0.15, torch::rand({2, 1, 11, 13}) * 9 + 0.5,
                                            torch::zeros({2, 1, 11, 13}));
  const std::vector<int64_t> windows = {1, 5, 15, 31};
  const torch::Tensor got = SparseFillChannels(random, windows);
  const auto r = random.accessor<float, 4>();
  for (size_t w = 0; w < windows.size(); ++w)
    for (int64_t b = 0; b < 2; ++b)
      for (int64_t y = 0; y < 11; ++y)
        for (int64_t x = 0; x < 13; ++x) {
          const int64_t h = windows[w] / 2;
          double sum = 0;
          int count = 0;
          for (int64_t v = std::max<int64_t>(0, y - h); v <= std::min<int64_t>(10, y + h); ++v)
            for (int64_t u = std::max<int64_t>(0, x - h); u <= std::min<int64_t>(12, x + h); ++u)
              if (r[b][0][v][u] > 0) sum += r[b][0][v][u], ++count;
          EXPECT_NEAR(got[b][2 * w][y][x].item<float>(), count ? sum / count : 0.0, 1e-5) << windows[w] << " " << y << " " << x;
          EXPECT_EQ(got[b][2 * w + 1][y][x].item<float>(), count ? 1.0f : 0.0f);
        }
}

// The volume of `builder` for a random 32 x 48 image with one 3 m sample at (y, x), checked for its size and
// finiteness; with the image and the sparse depth it came from.
struct OneSampleVolume {
  torch::Tensor rgb, sparse, volume;
};
OneSampleVolume VolumeOfOneSample(CostVolumeBuilder& builder, int64_t out_channels, int64_t y, int64_t x) {
  OneSampleVolume r;
  r.rgb = torch::rand({1, 3, 32, 48});
  r.sparse = torch::zeros({1, 1, 32, 48});
  r.sparse[0][0][y][x] = 3.0;
  r.volume = builder->forward(r.rgb, r.sparse);
  EXPECT_EQ(r.volume.sizes(), (std::vector<int64_t>{1, out_channels, 16, 8, 12}));
  EXPECT_TRUE(torch::isfinite(r.volume).all().item<bool>());
  return r;
}

TEST(CostVolumeBuilder, SparseFillWidensTheEncoderInput) {
  Config c = DefaultConfig();
  c.Set("model.cost_volume.encoder_sparse_fill_px", std::vector<int64_t>{5, 17});
  const DepthPlanes planes = DepthPlanes::FromConfig(c);
  const CostVolumeOptions options = ReadOptions<CostVolumeOptions>(c);
  ASSERT_EQ(options.encoder_sparse_fill_px, (std::vector<int64_t>{5, 17}));
  EXPECT_EQ(options.EncoderInputChannels(), 8);
  torch::manual_seed(3);
  CostVolumeBuilder builder(options, planes);
  builder->eval();
  auto first_conv_inputs = [&] {
    for (const auto& p : builder->named_parameters())
      if (p.key().rfind("encoder.", 0) == 0 && p.value().dim() == 4) return p.value().size(1);
    return int64_t{-1};
  };
  EXPECT_EQ(first_conv_inputs(), 8);
  VolumeOfOneSample(builder, options.out_channels, 8, 8);
  Config bad = DefaultConfig();
  bad.Set("model.cost_volume.encoder_sparse_fill_px", std::vector<int64_t>{6});
  EXPECT_THROW(ReadOptions<CostVolumeOptions>(bad), Error);
}

TEST(NearestSamplePrior, EveryPixelTakesItsNearestSampleAndItsDistance) {
  torch::Tensor sparse = torch::zeros({2, 1, 20, 30});
  sparse[0][0][2][3] = 2.0;
  sparse[0][0][15][25] = 5.0;
  // Frame 1 has no samples: depth 0, distance at the cap.
  const torch::Tensor prior = NearestSamplePrior(sparse);
  ASSERT_EQ(prior.sizes(), (std::vector<int64_t>{2, 2, 20, 30}));
  auto at = [&](int64_t b, int64_t c, int64_t y, int64_t x) { return prior[b][c][y][x].item<float>(); };
  EXPECT_EQ(at(0, 0, 2, 3), 2.0f);
  EXPECT_EQ(at(0, 1, 2, 3), 0.0f);
  EXPECT_EQ(at(0, 0, 5, 7), 2.0f);
  EXPECT_NEAR(at(0, 1, 5, 7), 5.0 / kPriorDistanceUnitPx, 1e-6);  // a 3-4-5 triangle
  EXPECT_EQ(at(0, 0, 19, 29), 5.0f);
  EXPECT_TRUE((prior[1][0] == 0).all().item<bool>());
  EXPECT_TRUE((prior[1][1] == static_cast<float>(kPriorDistanceCap)).all().item<bool>());

  // Against the exact nearest sample by brute force, random samples at three densities: the jump flood
  // finds a sample at the exact nearest distance (to rounding) for all but a few pixels, and is never
  // more than a pixel off.
  torch::manual_seed(11);
  for (const double density : {0.002, 0.02, 0.2}) {
    const int64_t H = 37, W = 53;
    const torch::Tensor s = torch::where(torch::rand({1, 1, H, W}) < density, torch::rand({1, 1, H, W}) * 9 + 0.5,
                                         torch::zeros({1, 1, H, W}));
    s[0][0][H / 2][W / 2] = 1.5;  // at least one sample
    const torch::Tensor got = NearestSamplePrior(s);
    const auto r = s.accessor<float, 4>();
    int64_t exact = 0;
    for (int64_t y = 0; y < H; ++y)
      for (int64_t x = 0; x < W; ++x) {
        double best = std::numeric_limits<double>::infinity();
        for (int64_t v = 0; v < H; ++v)
          for (int64_t u = 0; u < W; ++u)
            if (r[0][0][v][u] > 0) best = std::min(best, std::hypot(double(v - y), double(u - x)));
        const double d = got[0][1][y][x].item<double>() * kPriorDistanceUnitPx;
        if (best / kPriorDistanceUnitPx >= kPriorDistanceCap) continue;
        EXPECT_GE(d, best - 1e-3) << density << " " << y << " " << x;
        EXPECT_LE(d, best + 1.0) << density << " " << y << " " << x;
        if (std::abs(d - best) < 1e-3) ++exact;
        EXPECT_GT(got[0][0][y][x].item<float>(), 0.0f);
      }
    EXPECT_GE(exact, H * W * 99 / 100) << density;
  }
}

TEST(NeighbourSampleFill, BlendsTheSamplesAroundEachPixelByInverseSquaredDistance) {
  // One row, samples at x = 0 (2 m) and x = 8 (4 m).
  const torch::Tensor sparse = torch::tensor({2.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 4.0f}).view({1, 1, 1, 9});
  const torch::Tensor fill = NeighbourSampleFill(sparse);
  ASSERT_EQ(fill.sizes(), (std::vector<int64_t>{1, 2, 1, 9}));
  // A sample's own pixel keeps its depth exactly (its neighbours at 1 px see the same sample).
  EXPECT_FLOAT_EQ(fill[0][0][0][0].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(fill[0][0][0][8].item<float>(), 4.0f);
  // x = 3: nearest is x = 0 at 3 px; the pixel 3 px to the right (x = 6) sees x = 8, 5 px away.
  const double w0 = 1.0 / 9.0, w8 = 1.0 / 25.0;
  EXPECT_NEAR(fill[0][0][0][3].item<float>(), (2.0 * w0 + 4.0 * w8) / (w0 + w8), 1e-5);
  // Half-way the two weigh the same; nearest fill would give either 2 or 4.
  EXPECT_NEAR(fill[0][0][0][4].item<float>(), 3.0, 1e-5);
  // The distance channel is the prior's.
  EXPECT_TRUE(torch::allclose(fill.narrow(1, 1, 1), NearestSamplePrior(sparse).narrow(1, 1, 1)));
}

TEST(NeighbourSampleFill, KeepsAConstantSceneAndFramesWithoutSamples) {
  torch::manual_seed(5);
  const torch::Tensor sparse =
      torch::where(torch::rand({2, 1, 20, 30}) < 0.02, torch::full({2, 1, 20, 30}, 3.5f), torch::zeros({2, 1, 20, 30}));
  sparse[0][0][0][0] = 3.5f;
  sparse[1] = 0.0f;  // the second frame has none
  const torch::Tensor fill = NeighbourSampleFill(sparse);
  EXPECT_TRUE(torch::allclose(fill[0][0], torch::full({20, 30}, 3.5f), 0.0, 1e-5));
  EXPECT_TRUE(fill[1][0].eq(0).all().item<bool>());
  EXPECT_TRUE(fill[1][1].eq(kPriorDistanceCap).all().item<bool>());
  EXPECT_THROW(NeighbourSampleFill(torch::zeros({1, 2, 4, 4})), Error);
}

TEST(NearestSamplePrior, TentOverThePlanesPutsTheDepthBetweenItsTwoPlanes) {
  const DepthPlanes planes(1.0, 16.0, 16);  // step 1 m
  torch::Tensor depth = torch::zeros({1, 1, 1, 4});
  depth[0][0][0][0] = 3.25;  // planes 2 and 3: 0.75 / 0.25
  depth[0][0][0][1] = 0.2;   // below d_min: plane 0
  depth[0][0][0][2] = 40.0;  // beyond d_max: plane 15
  // [0][0][0][3] = 0: no prior, no weight
  const torch::Tensor tent = PlaneTent(depth, planes);
  ASSERT_EQ(tent.sizes(), (std::vector<int64_t>{1, 1, 16, 1, 4}));
  EXPECT_NEAR(tent[0][0][2][0][0].item<float>(), 0.75f, 1e-6);
  EXPECT_NEAR(tent[0][0][3][0][0].item<float>(), 0.25f, 1e-6);
  EXPECT_NEAR(tent.select(4, 0).sum().item<float>(), 1.0f, 1e-6);
  EXPECT_EQ(tent[0][0][0][0][1].item<float>(), 1.0f);
  EXPECT_EQ(tent[0][0][15][0][2].item<float>(), 1.0f);
  EXPECT_EQ(tent.select(4, 3).abs().sum().item<float>(), 0.0f);
}

TEST(CostVolumeBuilder, NearestSamplePriorWidensTheEncoderAndTheUNetAndReachesTheOutput) {
  Config c = DefaultConfig();
  c.Set("model.cost_volume.sparse_prior", std::string("nearest"));
  const DepthPlanes planes = DepthPlanes::FromConfig(c);
  const CostVolumeOptions options = ReadOptions<CostVolumeOptions>(c);
  EXPECT_EQ(options.EncoderInputChannels(), 6);
  torch::manual_seed(3);
  CostVolumeBuilder builder(options, planes);
  builder->eval();
  OneSampleVolume run = VolumeOfOneSample(builder, options.out_channels, 4, 4);
  // The encoder reads 2 more channels, the U-Net's first conv 2 more blocks (the tent and the distance).
  Config plain = DefaultConfig();
  CostVolumeBuilder without(ReadOptions<CostVolumeOptions>(plain), DepthPlanes::FromConfig(plain));
  auto first_weight_inputs = [](CostVolumeBuilder& m, const std::string& prefix) {
    for (const auto& p : m->named_parameters())
      if (p.key().rfind(prefix, 0) == 0 && p.value().dim() >= 4) return p.value().size(1);
    return int64_t{-1};
  };
  EXPECT_EQ(first_weight_inputs(builder, "encoder."), 6);
  EXPECT_EQ(first_weight_inputs(without, "encoder."), 4);
  EXPECT_EQ(first_weight_inputs(builder, "unet."), first_weight_inputs(without, "unet.") + 2);
  // The prior follows the sample's depth.
  run.sparse[0][0][4][4] = 6.0;
  EXPECT_GT((builder->forward(run.rgb, run.sparse) - run.volume).abs().max().item<float>(), 1e-3);
  // The neighbour fill as the prior: the same widths, another volume once two samples blend.
  Config n = c;
  n.Set("model.cost_volume.sparse_prior", std::string("neighbours"));
  const CostVolumeOptions neighbour_options = ReadOptions<CostVolumeOptions>(n);
  EXPECT_EQ(neighbour_options.EncoderInputChannels(), 6);
  torch::manual_seed(3);
  CostVolumeBuilder neighbour(neighbour_options, planes);
  neighbour->eval();
  run.sparse[0][0][12][12] = 2.0;
  EXPECT_GT((neighbour->forward(run.rgb, run.sparse) - builder->forward(run.rgb, run.sparse)).abs().max().item<float>(),
            1e-4);
  Config bad = DefaultConfig();
  EXPECT_THROW(bad.MergeOverrides({"model.cost_volume.sparse_prior=bilinear"}); ReadOptions<CostVolumeOptions>(bad), Error);
}

}  // namespace
}  // namespace rayfusion

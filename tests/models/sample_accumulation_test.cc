#include "models/sample_accumulation.h"

#include <gtest/gtest.h>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "models/model_registry.h"
#include "models/rayfusion_model.h"

namespace rayfusion {
namespace {

// 8 x 12 pixels, fx = fy = 10, principal point (6, 4).
torch::Tensor TestK() { return torch::tensor({{10.0, 0.0, 6.0}, {0.0, 10.0, 4.0}, {0.0, 0.0, 1.0}}).unsqueeze(0); }

torch::Tensor Pose(double x_m, double z_m = 0.0) {
  torch::Tensor T = torch::eye(4).unsqueeze(0);
  T[0][0][3] = x_m;
  T[0][2][3] = z_m;
  return T;
}

// Carried samples with (row, col, depth, age) entries.
torch::Tensor Samples(std::initializer_list<std::tuple<int, int, float, float>> entries) {
  torch::Tensor s = torch::zeros({1, 2, 8, 12});
  for (const auto& [r, c, d, a] : entries) {
    s[0][0][r][c] = d;
    s[0][1][r][c] = a;
  }
  return s;
}

TEST(SampleAccumulation, StillCameraKeepsEverySampleOneFrameOlder) {
  const torch::Tensor s = Samples({{2, 3, 2.0f, 0.0f}, {7, 11, 5.5f, 3.0f}});
  const torch::Tensor r = ReprojectSamples(s, Pose(0), Pose(0), TestK(), 10, 0.1, 10.0);
  EXPECT_TRUE(torch::allclose(r[0][0], s[0][0]));
  EXPECT_FLOAT_EQ(r[0][1][2][3].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(r[0][1][7][11].item<float>(), 4.0f);
  EXPECT_EQ((r[0][0] > 0).sum().item<int64_t>(), 2);
}

TEST(SampleAccumulation, SampleMovesWithTheCameraByItsParallax) {
  // The camera moves 0.4 m to the right (+x): a point at 2 m moves 10 * 0.4 / 2 = 2 px to the left, and the
  // same point 0.4 m nearer (the camera moves forward) keeps its ray at the principal point.
  const torch::Tensor s = Samples({{4, 6, 2.0f, 0.0f}, {4, 9, 4.0f, 0.0f}});
  const torch::Tensor r = ReprojectSamples(s, Pose(0), Pose(0.4), TestK(), 10, 0.1, 10.0);
  EXPECT_FLOAT_EQ(r[0][0][4][4].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(r[0][0][4][8].item<float>(), 4.0f);  // 9 - 10 * 0.4 / 4 = 8
  EXPECT_EQ((r[0][0] > 0).sum().item<int64_t>(), 2);
  const torch::Tensor forward = ReprojectSamples(s, Pose(0), Pose(0, 0.4), TestK(), 10, 0.1, 10.0);
  EXPECT_NEAR(forward[0][0][4][6].item<float>(), 1.6f, 1e-6);
}

TEST(SampleAccumulation, NearestSampleWinsAPixelWithItsAge) {
  // Both land on (4, 4) after a 0.4 m move: the 2 m point from column 6, the 1 m point from column 8.
  const torch::Tensor s = Samples({{4, 6, 2.0f, 5.0f}, {4, 8, 1.0f, 1.0f}});
  const torch::Tensor r = ReprojectSamples(s, Pose(0), Pose(0.4), TestK(), 10, 0.1, 10.0);
  EXPECT_FLOAT_EQ(r[0][0][4][4].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(r[0][1][4][4].item<float>(), 2.0f);
  EXPECT_EQ((r[0][0] > 0).sum().item<int64_t>(), 1);
}

TEST(SampleAccumulation, DropsOldOutOfImageAndOutOfRangeSamples) {
  const torch::Tensor s = Samples({{1, 1, 2.0f, 9.0f},    // age 10 after this move: kept (max 10)
                                   {1, 2, 2.0f, 10.0f},   // age 11: dropped
                                   {4, 0, 1.0f, 0.0f},    // leaves the image in the sideways move below
                                   {6, 6, 9.8f, 0.0f}});  // 10.2 m after the camera moves back 0.4 m
  const torch::Tensor r = ReprojectSamples(s, Pose(0), Pose(0, -0.4), TestK(), 10, 0.1, 10.0);
  EXPECT_EQ((r[0][0] > 0).sum().item<int64_t>(), 2);
  EXPECT_FLOAT_EQ(r[0][1].max().item<float>(), 10.0f);
  EXPECT_LT(r[0][0].max().item<float>(), 3.0f) << "the sample beyond d_max is dropped";
  const torch::Tensor moved = ReprojectSamples(s, Pose(0), Pose(0.4), TestK(), 10, 0.1, 10.0);
  EXPECT_EQ(moved[0][0].index({4}).gt(0).sum().item<int64_t>(), 0) << "the 1 m sample at column 0 leaves the image";
}

TEST(SampleAccumulation, OwnSamplesOverwriteReprojectedOnesAtAgeZero) {
  const torch::Tensor reprojected = Samples({{2, 3, 2.0f, 4.0f}, {5, 5, 3.0f, 2.0f}});
  torch::Tensor own = torch::zeros({1, 1, 8, 12});
  own[0][0][2][3] = 2.5f;
  own[0][0][0][0] = 1.0f;
  const torch::Tensor m = MergeSamples(own, reprojected);
  EXPECT_FLOAT_EQ(m[0][0][2][3].item<float>(), 2.5f);
  EXPECT_FLOAT_EQ(m[0][1][2][3].item<float>(), 0.0f);
  EXPECT_FLOAT_EQ(m[0][0][5][5].item<float>(), 3.0f);
  EXPECT_FLOAT_EQ(m[0][1][5][5].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(m[0][0][0][0].item<float>(), 1.0f);
  EXPECT_EQ((m[0][0] > 0).sum().item<int64_t>(), 3);
  EXPECT_THROW(MergeSamples(torch::zeros({1, 1, 8, 10}), reprojected), Error);
}

DepthVideoModel Build(const std::string& name, std::vector<std::string> overrides) {
  Config cfg = DefaultConfig();
  cfg.Set("model.name", name);
  cfg.MergeOverrides(overrides);
  return BuildModel(cfg);
}

StepInput Frame(double x_m, uint64_t seed) {
  torch::manual_seed(seed);
  const int64_t H = 30, W = 46;  // padded to 32 x 48 inside the step
  StepInput in;
  in.rgb = torch::rand({1, 3, H, W});
  in.sparse_depth_m =
      torch::where(torch::rand({1, 1, H, W}) < 0.02, torch::rand({1, 1, H, W}) * 4 + 1, torch::zeros({1, 1, H, W}));
  in.K = torch::tensor({{40.0, 0.0, 23.0}, {0.0, 40.0, 15.0}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  in.cam_to_world = Pose(x_m);
  return in;
}

TEST(SampleAccumulation, FusedStepsCarryTheSamplesAndSingleViewIgnoresThem) {
  const std::vector<std::string> on = {"model.sample_accumulation.max_age_frames=4"};
  const DepthVideoModel model = Build("rayfusion", on), plain = Build("rayfusion", {});
  const DepthVideoModel single = Build("rayfusion_single_view", on);
  auto copy = [](const DepthVideoModel& from, const DepthVideoModel& to) {
    torch::NoGradGuard no_grad;
    auto dst = to->named_parameters();
    for (const auto& p : from->named_parameters()) dst[p.key()].copy_(p.value());
  };
  copy(model, plain);
  copy(model, single);
  for (const auto& m : {model, plain, single}) m->eval();
  torch::NoGradGuard no_grad;
  const StepInput f0 = Frame(0.0, 1), f1 = Frame(0.02, 2);
  const StepOutput a0 = model->Step(f0, {});
  ASSERT_TRUE(a0.state.samples.defined());
  EXPECT_EQ(a0.state.samples.sizes(), (std::vector<int64_t>{1, 2, 32, 48}));
  EXPECT_EQ((a0.state.samples.index({0, 0}) > 0).sum().item<int64_t>(), (f0.sparse_depth_m > 0).sum().item<int64_t>());
  EXPECT_FALSE(plain->Step(f0, {}).state.samples.defined());
  const StepOutput a1 = model->Step(f1, a0.state);
  const int64_t own = (f1.sparse_depth_m > 0).sum().item<int64_t>();
  const int64_t carried = (a1.state.samples.index({0, 0}) > 0).sum().item<int64_t>();
  EXPECT_GT(carried, own + own / 2) << "the previous frame's samples join this frame's";
  EXPECT_EQ((a1.state.samples.index({0, 1}) == 1).sum().item<int64_t>() + own, carried);
  // The carried samples change the fused step's output; without them it is the plain model's.
  const StepOutput p1 = plain->Step(f1, plain->Step(f0, {}).state);
  EXPECT_GT((a1.depth_m - p1.depth_m).abs().max().item<float>(), 1e-3);
  FusionState without = a0.state;
  without.samples = torch::Tensor();
  EXPECT_LT((model->Step(f1, without).depth_m - p1.depth_m).abs().max().item<float>(), 1e-6);
  // An invalid state carries nothing, and single-view never uses the previous frame.
  FusionState invalid = a0.state;
  invalid.valid = torch::zeros({1}, torch::kBool);
  EXPECT_EQ((model->Step(f1, invalid).state.samples.index({0, 0}) > 0).sum().item<int64_t>(), own);
  const StepOutput s1 = single->Step(f1, single->Step(f0, {}).state);
  EXPECT_EQ((s1.state.samples.index({0, 0}) > 0).sum().item<int64_t>(), own);
}

}  // namespace
}  // namespace rayfusion

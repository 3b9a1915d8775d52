#include "train/checkpoint.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "support/testing.h"
#include "support/tiny_module_test_util.h"
#include "train/lr_schedule.h"

namespace rayfusion {
namespace {

using testing::Tiny;

// Saves `model`'s weights alone (no optimiser, progress or config) as <dir>/ckpt.pt; returns the path.
std::string SaveWeightsOnly(const testing::TempDir& dir, Tiny& model) {
  const std::string path = (dir / "ckpt.pt").string();
  SaveCheckpoint(path, *model, "tiny", nullptr, {}, "");
  return path;
}

TEST(Checkpoint, RoundTripRestoresWeightsOptimizerProgressAndRng) {
  testing::TempDir dir;
  const std::string path = (dir / "ckpt.pt").string();
  torch::manual_seed(1);
  Tiny a;
  torch::optim::AdamW opt_a(a->parameters(), torch::optim::AdamWOptions(1e-2));
  for (int i = 0; i < 3; ++i) {
    opt_a.zero_grad();
    a->forward(torch::randn({5, 3})).pow(2).mean().backward();
    opt_a.step();
  }
  TrainingProgress progress;
  progress.epoch = 2;
  progress.step = 17;
  progress.batch_in_epoch = 3;
  progress.best_val_mae = 0.25;
  progress.elapsed_s = 123.5;
  SaveCheckpoint(path, *a, "tiny", &opt_a, progress, "model:\n  name: tiny\n");
  const auto expected_next = torch::randn({4});

  torch::manual_seed(99);
  Tiny b;
  torch::optim::AdamW opt_b(b->parameters(), torch::optim::AdamWOptions(1e-2));
  const auto info = LoadCheckpoint(path, *b, &opt_b, /*restore_rng=*/true);
  EXPECT_TRUE(torch::equal(torch::randn({4}), expected_next)) << "RNG state not restored";
  EXPECT_EQ(info.model_name, "tiny");
  EXPECT_EQ(info.progress.step, 17);
  EXPECT_EQ(info.progress.batch_in_epoch, 3);
  EXPECT_DOUBLE_EQ(info.progress.best_val_mae, 0.25);
  EXPECT_DOUBLE_EQ(info.progress.elapsed_s, 123.5) << "a resumed run's time budget counts its earlier training";
  EXPECT_NE(info.config_yaml.find("tiny"), std::string::npos);
  EXPECT_TRUE(torch::equal(a->fc->weight, b->fc->weight));
  EXPECT_TRUE(torch::equal(a->bn->running_mean, b->bn->running_mean));
  // One more identical step on both gives identical weights: the Adam moments came back too.
  const auto x = torch::randn({5, 3});
  opt_a.zero_grad();
  a->forward(x).pow(2).mean().backward();
  opt_a.step();
  opt_b.zero_grad();
  b->forward(x).pow(2).mean().backward();
  opt_b.step();
  EXPECT_TRUE(torch::allclose(a->fc->weight, b->fc->weight));
  EXPECT_EQ(ReadCheckpointInfo(path).progress.epoch, 2);
}

TEST(Checkpoint, MismatchedModelListsKeysAndShapes) {
  testing::TempDir dir;
  Tiny a(4);
  const std::string path = SaveWeightsOnly(dir, a);
  Tiny b(6);
  const std::string msg = testing::ErrorMessageOf([&] { LoadCheckpoint(path, *b, nullptr, false); });
  EXPECT_NE(msg.find("fc.weight"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[4, 3]"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[6, 3]"), std::string::npos) << msg;
  // Resuming training from a weights-only file is refused.
  Tiny c(4);
  torch::optim::AdamW opt(c->parameters());
  EXPECT_NE(testing::ErrorMessageOf([&] { LoadCheckpoint(path, *c, &opt, false); }).find("optimiser"), std::string::npos);
}

TEST(Checkpoint, TruncatedAndMissingFilesNameTheFile) {
  testing::TempDir dir;
  Tiny a;
  const std::string path = SaveWeightsOnly(dir, a);
  const auto size = std::filesystem::file_size(path);
  std::filesystem::resize_file(path, size / 2);
  Tiny b;
  EXPECT_NE(testing::ErrorMessageOf([&] { LoadCheckpoint(path, *b, nullptr, false); }).find("ckpt.pt"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([&] { ReadCheckpointInfo((dir / "none.pt").string()); }).find("does not exist"), std::string::npos);
  testing::WriteFile(dir / "text.pt", "not a checkpoint");
  EXPECT_NE(testing::ErrorMessageOf([&] { ReadCheckpointInfo((dir / "text.pt").string()); }).find("text.pt"), std::string::npos);
}

TEST(Checkpoint, NeverWritesNonFiniteWeightsOverAGoodFile) {
  testing::TempDir dir;
  Tiny a;
  const std::string path = SaveWeightsOnly(dir, a);
  const auto before = std::filesystem::file_size(path);
  {
    torch::NoGradGuard g;
    a->fc->weight[0][0] = NAN;
  }
  EXPECT_THROW(SaveCheckpoint(path, *a, "tiny", nullptr, {}, ""), Error);
  EXPECT_EQ(std::filesystem::file_size(path), before);
  Tiny b;
  EXPECT_NO_THROW(LoadCheckpoint(path, *b, nullptr, false));
  EXPECT_TRUE(AllParametersFinite(*b));
}

TEST(LrSchedule, MultiStepHalvesAtMilestonesAndSetsTheOptimizer) {
  LrScheduleOptions o;
  o.base_lr = 1e-3;
  o.milestones_epochs = {15, 10};
  o.gamma = 0.5;
  const LrSchedule s(o);
  EXPECT_DOUBLE_EQ(s.RateAt({0, 0, 0.0}), 1e-3);
  EXPECT_DOUBLE_EQ(s.RateAt({9, 500, 0.9}), 1e-3);
  EXPECT_DOUBLE_EQ(s.RateAt({10, 0, 0.0}), 5e-4);
  EXPECT_DOUBLE_EQ(s.RateAt({20, 0, 0.0}), 2.5e-4);
  Tiny t;
  torch::optim::AdamW opt(t->parameters(), torch::optim::AdamWOptions(1.0));
  s.Apply(opt, {12, 0, 0.0});
  EXPECT_DOUBLE_EQ(static_cast<torch::optim::AdamWOptions&>(opt.param_groups()[0].options()).lr(), 5e-4);
}

TEST(LrSchedule, CosineFallsFromTheRateToItsFloorOverTheBudget) {
  LrScheduleOptions o;
  o.kind = "cosine";
  o.base_lr = 1e-3;
  o.min_factor = 0.1;
  o.milestones_epochs = {1};  // ignored by the cosine
  const LrSchedule s(o);
  EXPECT_DOUBLE_EQ(s.RateAt({0, 0, 0.0}), 1e-3);
  EXPECT_NEAR(s.RateAt({5, 0, 0.5}), 1e-3 * (0.1 + 0.9 * 0.5), 1e-15);
  EXPECT_NEAR(s.RateAt({9, 0, 1.0}), 1e-4, 1e-15);
  EXPECT_NEAR(s.RateAt({9, 0, 3.0}), 1e-4, 1e-15) << "past the budget the rate stays at its floor";
  double previous = 1.0;
  for (double p = 0.0; p <= 1.0; p += 0.05) {
    EXPECT_LT(s.RateAt({0, 0, p}), previous);
    previous = s.RateAt({0, 0, p});
  }
}

TEST(LrSchedule, CosineWithADecayStartHoldsTheRateFirst) {
  LrScheduleOptions o;
  o.kind = "cosine";
  o.base_lr = 1e-3;
  o.min_factor = 0.0;
  o.decay_start = 0.6;
  const LrSchedule s(o);
  EXPECT_DOUBLE_EQ(s.RateAt({0, 0, 0.3}), 1e-3);
  EXPECT_DOUBLE_EQ(s.RateAt({0, 0, 0.6}), 1e-3);
  EXPECT_NEAR(s.RateAt({0, 0, 0.8}), 0.5e-3, 1e-15) << "half-way through the decay";
  EXPECT_NEAR(s.RateAt({0, 0, 1.0}), 0.0, 1e-15);
  o.decay_start = 1.0;
  EXPECT_THROW(LrSchedule{o}, Error);
}

TEST(LrSchedule, WarmupRampsLinearlyThenFollowsTheSchedule) {
  LrScheduleOptions o;
  o.base_lr = 1e-3;
  o.warmup_steps = 4;
  const LrSchedule s(o);
  EXPECT_DOUBLE_EQ(s.RateAt({0, 0, 0.0}), 0.25e-3);
  EXPECT_DOUBLE_EQ(s.RateAt({0, 2, 0.0}), 0.75e-3);
  EXPECT_DOUBLE_EQ(s.RateAt({0, 4, 0.0}), 1e-3);
}

TEST(LrSchedule, UnknownKindIsAnError) {
  LrScheduleOptions o;
  o.kind = "linear";
  EXPECT_THROW(LrSchedule{o}, Error);
}

}  // namespace
}  // namespace rayfusion

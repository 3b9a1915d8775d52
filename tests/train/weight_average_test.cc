#include "train/weight_average.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "support/testing.h"
#include "support/tiny_module_test_util.h"
#include "train/checkpoint.h"

namespace rayfusion {
namespace {

using testing::Tiny;

void TrainOneStep(Tiny& model, torch::optim::Optimizer& optimizer) {
  optimizer.zero_grad();
  // A target for the linear layer's own output (BatchNorm's normalised output alone gives it no gradient).
  const torch::Tensor x = torch::randn({6, 3});
  ((model->fc->forward(x) - 1).pow(2).mean() + model->forward(x).mean()).backward();
  optimizer.step();
}

TEST(WeightAverage, StartsAsACopyAndMovesByTheRampedDecay) {
  torch::manual_seed(3);
  Tiny trained, copy;
  WeightAverage average(copy.ptr(), *trained, 0.9);
  EXPECT_TRUE(torch::equal(copy->fc->weight, trained->fc->weight));
  EXPECT_FALSE(copy->fc->weight.requires_grad()) << "the average is never trained itself";
  EXPECT_FALSE(copy->is_training());

  // The ramp (1 + step) / (10 + step) caps the decay over the first steps, then `decay` holds.
  EXPECT_NEAR(average.DecayAt(0), 0.1, 1e-12);
  EXPECT_NEAR(average.DecayAt(8), 0.5, 1e-12);
  EXPECT_NEAR(average.DecayAt(1000), 0.9, 1e-12);

  torch::optim::SGD sgd(trained->parameters(), torch::optim::SGDOptions(0.1));
  trained->train();
  for (int64_t step = 1; step <= 3; ++step) {
    const torch::Tensor before_w = copy->fc->weight.clone();
    const torch::Tensor before_mean = copy->bn->running_mean.clone();
    TrainOneStep(trained, sgd);
    average.Update(*trained, 1000 + step);
    const double d = 0.9;
    EXPECT_TRUE(torch::allclose(copy->fc->weight, d * before_w + (1 - d) * trained->fc->weight, 1e-6, 1e-7));
    // BatchNorm statistics are averaged like weights; the batch counter (an integer) is copied.
    EXPECT_TRUE(torch::allclose(copy->bn->running_mean, d * before_mean + (1 - d) * trained->bn->running_mean, 1e-6, 1e-7));
    EXPECT_EQ(copy->bn->num_batches_tracked.item<int64_t>(), trained->bn->num_batches_tracked.item<int64_t>());
  }
  EXPECT_FALSE(torch::allclose(copy->fc->weight, trained->fc->weight)) << "the average lags the trained weights";
  average.CopyFrom(*trained);
  EXPECT_TRUE(torch::equal(copy->fc->weight, trained->fc->weight));
}

TEST(WeightAverage, RefusesAnotherArchitectureAndABadDecay) {
  Tiny trained(4), other(5), same(4);
  EXPECT_THROW(WeightAverage(other.ptr(), *trained, 0.9), Error);
  EXPECT_THROW(WeightAverage(same.ptr(), *trained, 1.0), Error);
  EXPECT_THROW(WeightAverage(same.ptr(), *trained, 0.0), Error);
}

TEST(WeightAverage, CheckpointsKeepTheAverageBesideTheTrainedWeights) {
  testing::TempDir dir;
  torch::manual_seed(4);
  Tiny trained, copy;
  WeightAverage average(copy.ptr(), *trained, 0.5);
  torch::optim::SGD sgd(trained->parameters(), torch::optim::SGDOptions(0.1));
  for (int64_t step = 1; step <= 20; ++step) {
    TrainOneStep(trained, sgd);
    average.Update(*trained, step);
  }
  ASSERT_FALSE(torch::allclose(copy->fc->weight, trained->fc->weight));
  const std::string with = (dir / "with.pt").string(), without = (dir / "without.pt").string();
  SaveCheckpoint(with, *trained, "tiny", &sgd, TrainingProgress{}, "", &average.averaged());
  SaveCheckpoint(without, *trained, "tiny", &sgd, TrainingProgress{}, "");
  EXPECT_TRUE(ReadCheckpointInfo(with).has_averaged_weights);
  EXPECT_FALSE(ReadCheckpointInfo(without).has_averaged_weights);

  Tiny loaded;
  CheckpointInfo info = LoadCheckpoint(with, *loaded, nullptr, false, CheckpointWeights::kAveragedIfPresent);
  EXPECT_TRUE(info.loaded_averaged);
  EXPECT_TRUE(torch::equal(loaded->fc->weight, copy->fc->weight));
  info = LoadCheckpoint(with, *loaded, nullptr, false, CheckpointWeights::kTrained);
  EXPECT_FALSE(info.loaded_averaged);
  EXPECT_TRUE(torch::equal(loaded->fc->weight, trained->fc->weight));
  // A file without an average gives the trained weights whatever is asked.
  info = LoadCheckpoint(without, *loaded, nullptr, false, CheckpointWeights::kAveragedIfPresent);
  EXPECT_FALSE(info.loaded_averaged);
  EXPECT_TRUE(torch::equal(loaded->fc->weight, trained->fc->weight));

  Tiny resumed_average;
  EXPECT_TRUE(LoadAveragedWeights(with, *resumed_average));
  EXPECT_TRUE(torch::equal(resumed_average->bn->running_var, copy->bn->running_var));
  EXPECT_FALSE(LoadAveragedWeights(without, *resumed_average));
  Tiny wider(5);
  EXPECT_THROW(LoadAveragedWeights(with, *wider), Error);

  EXPECT_EQ(ParseCheckpointWeights("averaged"), CheckpointWeights::kAveragedIfPresent);
  EXPECT_EQ(ParseCheckpointWeights("trained"), CheckpointWeights::kTrained);
  EXPECT_THROW(ParseCheckpointWeights("ema"), Error);
}

}  // namespace
}  // namespace rayfusion

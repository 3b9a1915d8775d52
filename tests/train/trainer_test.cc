#include "train/trainer.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>

#include "config/config_tree.h"
#include "core/error.h"
#include "core/file_util.h"
#include "data/synthetic_generator.h"
#include "models/model_registry.h"
#include "support/generated_data_test.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"
#include "train/checkpoint.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;

// Tiny synthetic videos (the built-in generator) so a few training steps take seconds.
class TrainerTest : public testing::GeneratedDataTest<TrainerTest> {
 public:
  static SyntheticOptions DataOptions() { return testing::TinyTrainingOptions(4); }

 protected:
  static Config MakeConfig(std::vector<std::string> extra) {
    std::vector<std::string> overrides = {"data.clip.stride=2", "train.batch_size=2"};
    overrides.insert(overrides.end(), extra.begin(), extra.end());
    Config cfg = LoadConfig("", testing::TinyTrainingOverrides(data_root(), overrides));
    return cfg;
  }

  static std::vector<torch::Tensor> Weights(const std::string& checkpoint, const Config& cfg,
                                            CheckpointWeights which = CheckpointWeights::kTrained) {
    DepthVideoModel model = BuildModel(cfg);
    LoadCheckpoint(checkpoint, *model, nullptr, false, which);
    std::vector<torch::Tensor> w;
    for (const auto& p : model->parameters()) w.push_back(p.detach().clone());
    for (const auto& b : model->buffers()) w.push_back(b.detach().clone());
    return w;
  }
};

TEST_F(TrainerTest, InterruptedAndResumedRunMatchesUninterruptedRun) {
  testing::TempDir runs;
  const Config full = MakeConfig({"train.max_steps=4"});
  const TrainSummary a = Trainer(full, (runs / "a").string(), false).Run();
  EXPECT_EQ(a.steps, 4);
  EXPECT_GT(a.last_val_mae, 0.0);

  // The same run stopped after 2 steps, then resumed to 4 with the run folder's own config.
  Trainer(MakeConfig({"train.max_steps=2"}), (runs / "b").string(), false).Run();
  const Config resumed = LoadRunConfig((runs / "b").string(), {"train.max_steps=4"});
  const TrainSummary b = Trainer(resumed, (runs / "b").string(), true).Run();
  EXPECT_EQ(b.steps, 4);

  const auto wa = Weights((runs / "a" / "checkpoints" / "last.pt").string(), full);
  const auto wb = Weights((runs / "b" / "checkpoints" / "last.pt").string(), full);
  ASSERT_EQ(wa.size(), wb.size());
  for (size_t i = 0; i < wa.size(); ++i) EXPECT_TRUE(torch::allclose(wa[i], wb[i], 1e-5, 1e-6)) << "tensor " << i;

  // The run folder has everything a user looks for.
  for (const char* f : {"config.yaml", "log.jsonl", "checkpoints/last.pt", "checkpoints/best.pt"})
    EXPECT_TRUE(fs::exists(runs / "b" / f)) << f;
  // The log of the resumed run has each step once.
  int train_records = 0;
  for (const auto& line : ReadLines(runs / "b" / "log.jsonl")) {
    if (line.find("\"type\":\"train\"") == std::string::npos) continue;
    ++train_records;
    // Every train record says how long the steps waited for the loader (ms per step since the last record).
    const nlohmann::json record = nlohmann::json::parse(line);
    ASSERT_TRUE(record.contains("loader_wait_ms_per_step")) << line;
    EXPECT_GE(record["loader_wait_ms_per_step"].get<double>(), 0.0);
    EXPECT_LT(record["loader_wait_ms_per_step"].get<double>(), 60000.0);
  }
  EXPECT_EQ(train_records, 4);
}

TEST_F(TrainerTest, KeepsAWeightAverageThatResumesExactlyAndIsWhatValidationJudges) {
  testing::TempDir runs;
  const Config full = MakeConfig({"train.max_steps=4", "train.ema_decay=0.9", "train.val_every_steps=2"});
  Trainer(full, (runs / "a").string(), false).Run();
  Trainer(MakeConfig({"train.max_steps=2", "train.ema_decay=0.9", "train.val_every_steps=2"}), (runs / "b").string(),
          false)
      .Run();
  Trainer(LoadRunConfig((runs / "b").string(), {"train.max_steps=4"}), (runs / "b").string(), true).Run();

  const std::string last_a = (runs / "a" / "checkpoints" / "last.pt").string();
  ASSERT_TRUE(ReadCheckpointInfo(last_a).has_averaged_weights);
  const auto trained = Weights(last_a, full);
  const auto averaged_a = Weights(last_a, full, CheckpointWeights::kAveragedIfPresent);
  const auto averaged_b =
      Weights((runs / "b" / "checkpoints" / "last.pt").string(), full, CheckpointWeights::kAveragedIfPresent);
  ASSERT_EQ(averaged_a.size(), averaged_b.size());
  bool differs_from_trained = false;
  for (size_t i = 0; i < averaged_a.size(); ++i) {
    EXPECT_TRUE(torch::allclose(averaged_a[i], averaged_b[i], 1e-5, 1e-6)) << "averaged tensor " << i;
    if (averaged_a[i].is_floating_point() && !torch::allclose(averaged_a[i], trained[i])) differs_from_trained = true;
  }
  EXPECT_TRUE(differs_from_trained) << "the average equals the trained weights";
  // Validation judged the averaged weights, and says so.
  int val_records = 0;
  for (const auto& line : ReadLines(runs / "a" / "log.jsonl")) {
    const nlohmann::json record = nlohmann::json::parse(line);
    if (record.value("type", "") != "val") continue;
    ++val_records;
    EXPECT_EQ(record.value("weights", ""), "averaged") << line;
  }
  EXPECT_GE(val_records, 2);
}

TEST_F(TrainerTest, RefusesToOverwriteARunAndReportsEmptyDataAndOversizedBatches) {
  testing::TempDir runs;
  Trainer(MakeConfig({"train.max_steps=1"}), (runs / "a").string(), false).Run();
  EXPECT_THROW(Trainer(MakeConfig({"train.max_steps=1"}), (runs / "a").string(), false).Run(), Error);

  testing::TempDir empty;
  try {
    Trainer(MakeConfig({"data.root=" + empty.path().string()}), (runs / "e").string(), false).Run();
    ADD_FAILURE() << "an empty data root was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(empty.path().string()), std::string::npos) << e.what();
  }
  try {
    Trainer(MakeConfig({"train.batch_size=64"}), (runs / "f").string(), false).Run();
    ADD_FAILURE() << "an oversized batch was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("train.batch_size"), std::string::npos) << e.what();
  }
}

TEST_F(TrainerTest, AFailedCheckpointWriteKeepsThePreviousLastPtAndNamesIt) {
  testing::TempDir runs;
  const fs::path run = runs / "a";
  Trainer(MakeConfig({"train.max_steps=2"}), run.string(), false).Run();
  const fs::path last = run / "checkpoints" / "last.pt";
  const std::string before = ReadTextFile(last);
  const Config resumed = LoadRunConfig(run.string(), {"train.max_steps=4"});
  std::string msg;
  {
    // The disk fills up 1 MB into every file: config.yaml and the log still fit, the step-4 checkpoint does not.
    ScopedWriteFault disk_full(1 << 20);
    msg = testing::ErrorMessageOf([&] { Trainer(resumed, run.string(), true).Run(); });
  }
  EXPECT_NE(msg.find(last.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find(std::strerror(ENOSPC)), std::string::npos) << msg;
  EXPECT_EQ(ReadTextFile(last), before) << "the previous last.pt was changed by the failed write";
  EXPECT_EQ(ReadCheckpointInfo(last.string()).progress.step, 2);
  for (const auto& entry : fs::directory_iterator(run / "checkpoints"))
    EXPECT_NE(entry.path().filename().string()[0], '.') << "temporary file left: " << entry.path();
  // With room on the disk again the run continues from that checkpoint.
  EXPECT_EQ(Trainer(resumed, run.string(), true).Run().steps, 4);
}

TEST(CheckFiniteLoss, NamesTheStepAndTheLastGoodCheckpoint) {
  EXPECT_NO_THROW(CheckFiniteLoss(1.5, 3, 0, "/nonexistent/last.pt"));
  testing::TempDir dir;
  testing::WriteFile(dir / "last.pt", "x");
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity()}) {
    try {
      CheckFiniteLoss(bad, 17, 2, (dir / "last.pt").string());
      ADD_FAILURE() << "accepted a non-finite loss";
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find("step 17"), std::string::npos) << msg;
      EXPECT_NE(msg.find((dir / "last.pt").string()), std::string::npos) << msg;
    }
  }
  try {
    CheckFiniteLoss(std::nan(""), 1, 0, (dir / "none.pt").string());
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("none (no checkpoint written yet)"), std::string::npos);
  }
}

}  // namespace
}  // namespace rayfusion

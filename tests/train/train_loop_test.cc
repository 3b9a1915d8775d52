#include "train/train_loop.h"

#include "train/hooks.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>

#include "core/error.h"
#include "core/file_util.h"
#include "support/testing.h"
#include "train/distributed.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// A state of `epochs` epochs of `batches` batches each; the fake step only counts.
TrainLoopState MakeState(int64_t epochs, int64_t batches) {
  TrainLoopState s;
  s.epochs = epochs;
  s.batches_per_epoch = batches;
  s.planned_steps = epochs * batches;
  return s;
}

// Runs `loop` with a step that counts steps, asks the hooks' stop vote at `elapsed_s` and runs AfterBackward.
void RunCounting(TrainLoop& loop, TrainLoopState& s, double elapsed_s = 0.0, double loss = 1.0) {
  int64_t in_epoch = 0;
  loop.Run(
      s, [&](int64_t, int64_t done) { in_epoch = done; },
      [&](TrainLoopState& st) {
        if (in_epoch == st.batches_per_epoch) return false;
        ++in_epoch;
        st.terms = {{"total", loss}, {"l1", loss}, {"ce", 0.0}};
        st.elapsed_s = elapsed_s;
        st.stop_voted = loop.StopVote(st);
        loop.AfterBackward(st);
        ++st.progress.step;
        ++st.progress.batch_in_epoch;
        return true;
      });
}

std::vector<json> Records(const fs::path& path, const std::string& type) {
  std::vector<json> out;
  if (!fs::exists(path)) return out;
  for (const auto& line : ReadLines(path)) {
    const json r = json::parse(line);
    if (r.value("type", "") == type) out.push_back(r);
  }
  return out;
}

// The "step" of each record, in order.
std::vector<int64_t> Steps(const std::vector<json>& records) {
  std::vector<int64_t> steps;
  for (const json& r : records) steps.push_back(r["step"].get<int64_t>());
  return steps;
}

TEST(TrainLoop, RunsEveryEpochToItsEnd) {
  TrainLoopState s = MakeState(3, 4);
  TrainLoop loop({});
  RunCounting(loop, s);
  EXPECT_EQ(s.progress.step, 12);
  EXPECT_EQ(s.epochs_completed, 3);
  EXPECT_EQ(s.progress.epoch, 3);
  EXPECT_FALSE(s.stopped_early);
}

TEST(LimitHook, StopsAtMaxSteps) {
  TrainLoopState s = MakeState(3, 5);
  LimitHook limits(7, 0.0);
  TrainLoop loop({&limits});
  RunCounting(loop, s);
  EXPECT_EQ(s.progress.step, 7);
  EXPECT_TRUE(s.stop);
  EXPECT_TRUE(s.stopped_early);
  EXPECT_EQ(s.stop_reason, "train.max_steps");
  EXPECT_EQ(s.epochs_completed, 1);
  EXPECT_EQ(s.progress.epoch, 1);
  EXPECT_EQ(s.progress.batch_in_epoch, 2);
}

TEST(LimitHook, VotesToStopWhenOutOfTime) {
  LimitHook limits(0, 10.0);
  TrainLoopState s = MakeState(1, 5);
  s.elapsed_s = 9.9;
  EXPECT_FALSE(limits.StopVote(s));
  s.elapsed_s = 10.0;
  EXPECT_TRUE(limits.StopVote(s));
  TrainLoop loop({&limits});
  RunCounting(loop, s, /*elapsed_s=*/11.0);
  EXPECT_EQ(s.progress.step, 1);
  EXPECT_TRUE(s.stopped_early);
  EXPECT_EQ(s.stop_reason, "train.max_time_s");
  // No limits: all steps run.
  LimitHook none(0, 0.0);
  TrainLoopState all = MakeState(1, 5);
  TrainLoop unlimited({&none});
  RunCounting(unlimited, all, 1e9);
  EXPECT_EQ(all.progress.step, 5);
}

TEST(FiniteLossHook, ThrowsNamingTheStepBeforeTheUpdate) {
  testing::TempDir dir;
  FiniteLossHook guard(dir / "last.pt");
  TrainLoopState s = MakeState(2, 3);
  TrainLoop loop({&guard});
  const std::string message = testing::ErrorMessageOf(
      [&] { RunCounting(loop, s, 0.0, std::numeric_limits<double>::quiet_NaN()); });
  EXPECT_NE(message.find("at step 1 (epoch 0)"), std::string::npos) << message;
  EXPECT_NE(message.find("none (no checkpoint written yet)"), std::string::npos) << message;
  EXPECT_EQ(s.progress.step, 0);  // thrown before the optimiser step
  TrainLoopState fine = MakeState(1, 2);
  TrainLoop ok({&guard});
  EXPECT_NO_THROW(RunCounting(ok, fine));
}

// A saver that writes the step into the file.
CheckpointSaver FakeSaver(std::vector<std::string>* saved) {
  return [saved](const fs::path& path, TrainLoopState& s) {
    testing::WriteFile(path, std::to_string(s.progress.step));
    saved->push_back(StrCat(path.filename().string(), "@", s.progress.step));
  };
}

TEST(PeriodicCheckpointHook, WritesLastAndKeepsTheTwoNewestSnapshots) {
  testing::TempDir dir;
  DistributedContext dist(DistributedOptions{});
  std::vector<std::string> saved;
  PeriodicCheckpointHook checkpoints(&dist, FakeSaver(&saved), dir.path(), 2);
  TrainLoopState s = MakeState(1, 7);
  TrainLoop loop({&checkpoints});
  RunCounting(loop, s);
  EXPECT_EQ(saved, (std::vector<std::string>{"last.pt@2", "last.pt@4", "last.pt@6", "last.pt@7"}));
  EXPECT_TRUE(fs::exists(dir / "last.pt"));
  EXPECT_EQ(ReadLines(dir / "last.pt").at(0), "7");
  EXPECT_FALSE(fs::exists(dir / "step_2.pt"));
  EXPECT_FALSE(fs::exists(dir / "step_4.pt"));
  EXPECT_TRUE(fs::exists(dir / "step_6.pt"));
  EXPECT_TRUE(fs::exists(dir / "step_7.pt"));
  EXPECT_EQ(s.last_checkpoint, (dir / "last.pt").string());
}

TEST(BestCheckpointHook, SavesOnlyOnImprovementWithFrames) {
  testing::TempDir dir;
  std::vector<std::string> saved;
  BestCheckpointHook best(FakeSaver(&saved), dir / "best.pt");
  TrainLoopState s;
  s.progress.step = 1;
  best.OnValidation(s, {0.5, 10});
  s.progress.step = 2;
  best.OnValidation(s, {0.6, 10});  // worse
  s.progress.step = 3;
  best.OnValidation(s, {0.1, 0});   // no frames scored
  s.progress.step = 4;
  best.OnValidation(s, {0.4, 10});
  EXPECT_EQ(saved, (std::vector<std::string>{"best.pt@1", "best.pt@4"}));
  EXPECT_DOUBLE_EQ(s.progress.best_val_mae, 0.4);
}

TEST(ValidationHook, ValidatesAtStartEveryNStepsAndAtTheEndOnce) {
  testing::TempDir dir;
  DistributedContext dist(DistributedOptions{});
  JsonlLog log(dir / "log.jsonl");
  std::vector<std::string> saved;
  BestCheckpointHook best(FakeSaver(&saved), dir / "best.pt");
  double mae = 1.0;
  auto evaluate = [&] {
    EvaluationResult r;
    r.frames = 3;
    r.mean.mae = mae;
    mae = mae == 1.0 ? 2.0 : 0.5;  // 1, 2, 0.5, 0.5
    return r;
  };
  ValidationHook validation(&dist, &log, evaluate, {3, MetricOptions{}, "averaged"}, {&best});
  TrainLoopState s = MakeState(1, 7);
  TrainLoop loop({&validation});
  RunCounting(loop, s);
  const auto vals = Records(dir / "log.jsonl", "val");
  ASSERT_EQ(Steps(vals), (std::vector<int64_t>{0, 3, 6, 7}));
  EXPECT_EQ(vals[0]["weights"], "averaged");
  EXPECT_DOUBLE_EQ(s.first_val_mae, 1.0);
  EXPECT_DOUBLE_EQ(s.last_val_mae, 0.5);
  EXPECT_EQ(saved, (std::vector<std::string>{"best.pt@0", "best.pt@6"}));

  // Resumed, ending on a validated step: no start validation, no second one at the end.
  testing::TempDir dir2;
  JsonlLog log2(dir2 / "log.jsonl");
  ValidationHook again(&dist, &log2, evaluate, {3, MetricOptions{}, "trained"}, {});
  TrainLoopState r = MakeState(1, 6);
  r.resumed = true;
  TrainLoop resumed({&again});
  RunCounting(resumed, r);
  const auto vals2 = Records(dir2 / "log.jsonl", "val");
  EXPECT_EQ(Steps(vals2), (std::vector<int64_t>{3, 6}));

  // No validation split: nothing.
  testing::TempDir dir3;
  JsonlLog log3(dir3 / "log.jsonl");
  ValidationHook none(&dist, &log3, nullptr, {3, MetricOptions{}, "trained"}, {});
  TrainLoopState n = MakeState(1, 4);
  TrainLoop without({&none});
  RunCounting(without, n);
  EXPECT_TRUE(Records(dir3 / "log.jsonl", "val").empty());
  EXPECT_LT(n.first_val_mae, 0);
}

TEST(LogHook, WritesATrainRecordEveryNStepsAndOnTheLastPlannedStep) {
  testing::TempDir dir;
  JsonlLog log(dir / "log.jsonl");
  LogHook writer(&log, /*is_main=*/true, 2, /*has_refinement=*/false, 0.0);
  TrainLoopState s = MakeState(1, 5);
  TrainLoop loop({&writer});
  RunCounting(loop, s, 1.0);
  const auto records = Records(dir / "log.jsonl", "train");
  ASSERT_EQ(Steps(records), (std::vector<int64_t>{2, 4, 5}));
  for (const char* key : {"loss", "l1", "ce", "lr", "frames_per_s", "eta_s", "elapsed_s", "loader_wait_ms_per_step",
                          "frames", "grad_norm", "epoch"})
    EXPECT_TRUE(records[0].contains(key)) << key;
  // Other ranks write nothing.
  testing::TempDir dir2;
  JsonlLog log2(dir2 / "log.jsonl");
  LogHook quiet(&log2, /*is_main=*/false, 2, false, 0.0);
  TrainLoopState q = MakeState(1, 5);
  TrainLoop other({&quiet});
  RunCounting(other, q, 1.0);
  EXPECT_TRUE(Records(dir2 / "log.jsonl", "train").empty());
}

TEST(JsonlLog, TruncateAfterKeepsRecordsUpToTheStepAndDropsCutLines) {
  testing::TempDir dir;
  testing::WriteFile(dir / "log.jsonl", "{\"step\":1}\n{\"step\":5}\n{\"step\":3}\n{\"step\":");
  JsonlLog log(dir / "log.jsonl");
  log.TruncateAfter(3);
  EXPECT_EQ(ReadLines(dir / "log.jsonl"), (std::vector<std::string>{"{\"step\":1}", "{\"step\":3}"}));
}

}  // namespace
}  // namespace rayfusion

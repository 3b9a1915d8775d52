// The hooks of the training loop (train/train_loop.h), each one thing around a step: the JSONL log and
// the progress line, validation and the best checkpoint, periodic checkpoints, the step and time limits, the
// NaN guard and the distributed weight check. Trainer (train/trainer.h) builds them in this order.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "eval/depth_metrics.h"
#include "eval/sequence_evaluator.h"
#include "train/train_loop.h"

namespace torch::nn {
class Module;
}

namespace rayfusion {

class DistributedContext;

// Appends one JSON line and fsyncs it (AppendLineDurably), so a crash or a power loss loses at most the line
// being written.
class JsonlLog {
 public:
  explicit JsonlLog(std::filesystem::path path) : path_(std::move(path)) {}
  // Keeps only records whose step is <= `step` (a resumed run replays the steps after its checkpoint).
  void TruncateAfter(int64_t step);
  void Write(const nlohmann::json& record);

 private:
  std::filesystem::path path_;
};

// Writes a checkpoint of the training state at `path` (the trainer's: model, optimiser, progress, average).
using CheckpointSaver = std::function<void(const std::filesystem::path& path, TrainLoopState& state)>;

// The "train" record of log.jsonl and the progress line, on the steps BeforeStep marks (every
// log_every_steps and the last planned step, on rank 0).
class LogHook : public TrainHook {
 public:
  LogHook(JsonlLog* log, bool is_main, int64_t log_every_steps, bool has_refinement, double max_time_s)
      : log_(log), is_main_(is_main), every_(log_every_steps), has_refinement_(has_refinement), max_time_s_(max_time_s) {}
  void BeforeStep(TrainLoopState& s) override;
  void AfterStep(TrainLoopState& s) override;

 private:
  JsonlLog* log_;
  bool is_main_;
  int64_t every_;
  bool has_refinement_;
  double max_time_s_;
  double loader_wait_s_ = 0.0;  // summed since the last logged step
  std::map<std::string, double> phase_ms_;  // each phase's ms summed since the last logged step
  int64_t steps_since_log_ = 0;
};

// A validation's outcome as a best-checkpoint rule sees it.
struct ValidationScore {
  double mae = -1;
  int64_t frames = 0;
};

// Told of each validation, inside rank 0's turn (MainOnly), before the periodic checkpoint of that step.
class ValidationObserver {
 public:
  virtual ~ValidationObserver() = default;
  virtual void OnValidation(TrainLoopState& state, const ValidationScore& score) = 0;
};

// best.pt whenever a validation with frames improves on state.progress.best_val_mae.
class BestCheckpointHook : public ValidationObserver {
 public:
  BestCheckpointHook(CheckpointSaver save, std::filesystem::path best_path)
      : save_(std::move(save)), best_path_(std::move(best_path)) {}
  void OnValidation(TrainLoopState& state, const ValidationScore& score) override;

 private:
  CheckpointSaver save_;
  std::filesystem::path best_path_;
};

// Validation on rank 0 (the others wait): at the start of a fresh run and every val_every_steps when
// val_every_steps > 0, and at the end unless the last step was just validated. `evaluate` runs the judged
// weights over the validation split (nullptr = no validation split); each result is a "val" record of the
// log and a console line, then goes to the observers.
class ValidationHook : public TrainHook {
 public:
  struct Options {
    int64_t every_steps = 0;
    MetricOptions metric;
    std::string weights = "trained";  // the record's "weights": "averaged" or "trained"
  };
  ValidationHook(DistributedContext* dist, JsonlLog* log, std::function<EvaluationResult()> evaluate, Options options,
                 std::vector<ValidationObserver*> observers)
      : dist_(dist), log_(log), evaluate_(std::move(evaluate)), options_(std::move(options)), observers_(std::move(observers)) {}
  void BeforeTrain(TrainLoopState& s) override;
  void AfterStep(TrainLoopState& s) override;
  void AfterTrain(TrainLoopState& s) override;
  void Validate(TrainLoopState& s);  // rank 0's part

 private:
  DistributedContext* dist_;
  JsonlLog* log_;
  std::function<EvaluationResult()> evaluate_;
  Options options_;
  std::vector<ValidationObserver*> observers_;
};

// last.pt and a step_<N>.pt snapshot every `every_steps` and at the end (rank 0); the two newest snapshots
// this process wrote are kept.
class PeriodicCheckpointHook : public TrainHook {
 public:
  PeriodicCheckpointHook(DistributedContext* dist, CheckpointSaver save, std::filesystem::path checkpoint_dir,
                         int64_t every_steps)
      : dist_(dist), save_(std::move(save)), dir_(std::move(checkpoint_dir)), every_(every_steps) {}
  void AfterStep(TrainLoopState& s) override;
  void AfterTrain(TrainLoopState& s) override;
  void Save(TrainLoopState& s);  // rank 0's part
  std::filesystem::path LastPath() const { return dir_ / "last.pt"; }

 private:
  DistributedContext* dist_;
  CheckpointSaver save_;
  std::filesystem::path dir_;
  int64_t every_;
  std::vector<std::filesystem::path> snapshots_;
};

// Stops after max_steps steps in all (0 = none) or max_time_s training seconds (0 = none; a rank's vote, so
// one rank's clock running out stops all on the same step).
class LimitHook : public TrainHook {
 public:
  LimitHook(int64_t max_steps, double max_time_s) : max_steps_(max_steps), max_time_s_(max_time_s) {}
  // A resumed run whose budget is already spent trains no step at all.
  void BeforeTrain(TrainLoopState& s) override;
  bool StopVote(const TrainLoopState& s) const override;
  void AfterStep(TrainLoopState& s) override;

 private:
  int64_t max_steps_;
  double max_time_s_;
};

// Stops training on a non-finite loss (CheckFiniteLoss, trainer.h) before the optimiser steps.
class FiniteLossHook : public TrainHook {
 public:
  explicit FiniteLossHook(std::filesystem::path last_checkpoint) : last_checkpoint_(std::move(last_checkpoint)) {}
  void AfterBackward(TrainLoopState& s) override;

 private:
  std::filesystem::path last_checkpoint_;
};

// After the last step of a distributed run: identical updates keep the ranks' weights bit-identical; a
// difference means a rank diverged (a warning, and a "distributed" record of the log). Unsynchronised
// BatchNorm statistics legitimately differ (rank 0's are the ones saved).
class DistributedCheckHook : public TrainHook {
 public:
  DistributedCheckHook(DistributedContext* dist, torch::nn::Module* model, JsonlLog* log, bool sync_batchnorm)
      : dist_(dist), model_(model), log_(log), sync_batchnorm_(sync_batchnorm) {}
  void AfterTrain(TrainLoopState& s) override;

 private:
  DistributedContext* dist_;
  torch::nn::Module* model_;
  JsonlLog* log_;
  bool sync_batchnorm_;
};

// Stops training on a NaN or infinite loss with a message naming the step and the last good checkpoint
// (`last_checkpoint` may not exist yet). Checkpoints themselves refuse non-finite weights.
void CheckFiniteLoss(double loss, int64_t step, int64_t epoch, const std::string& last_checkpoint);

}  // namespace rayfusion

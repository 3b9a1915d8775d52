// The training loop and its hooks (after detectron2's TrainerBase + hooks and mmengine's runner): TrainLoop
// runs the epochs and steps and calls each TrainHook at fixed points; what happens around a step
// (checkpoints, validation, the log, limits, the NaN guard, the distributed check) is a hook of its own.
//
// One step, as TrainLoop::Run drives it (`step` is the caller's function, e.g. Trainer's clip step):
//   BeforeStep  (the log hook decides whether this step is logged: diagnostics are gathered while it runs)
//   step:  next batch, forward/backward, then StopVote of every hook (this rank's wish to stop, e.g. out of
//          time), sent with the gradient all-reduce so that every rank stops on the same step, then
//          AfterBackward (the NaN guard), then the optimiser step
//   AfterStep   (log, validation, periodic checkpoint, limits; a hook may set state.stop)
// and BeforeTrain / AfterEpoch (each epoch run to its end) / AfterTrain around them. Hooks run on every rank
// and decide themselves what rank 0 alone does (DistributedContext::is_main / MainOnly).
#pragma once

#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "eval/depth_metrics.h"
#include "eval/sequence_evaluator.h"
#include "train/checkpoint.h"

namespace rayfusion {

class DistributedContext;

// Training seconds across resumes: those before this process (a checkpoint's elapsed_s) plus its own.
struct TrainClock {
  double before_s = 0.0;
  std::chrono::steady_clock::time_point start = std::chrono::steady_clock::now();
  double ElapsedS() const;
};

// What the loop and its hooks share.
struct TrainLoopState {
  TrainingProgress progress;          // epoch, steps done, batch in epoch, best validation MAE, lr, elapsed
  int64_t epochs = 1;                 // train.epochs
  int64_t planned_steps = 0;          // steps this run is planned to reach (max_steps or all epochs)
  int64_t batches_per_epoch = 0;      // of this rank
  int64_t start_step = 0;             // progress.step when this process started training
  int64_t clips_per_step = 1;         // the global batch
  bool resumed = false;
  TrainClock clock;
  // The step being run (set by the step function).
  bool log_this_step = false;         // decided in BeforeStep, before the step runs
  double loader_wait_s = 0.0;         // this step's wait for its batch
  std::map<std::string, double> phase_ms;  // this step's time per phase, ms (ClipTrainStep: forward, loss,
                                           // backward, diagnostics, grad_norms, all_reduce, grad_clip,
                                           // optimizer, weight_average)
  int64_t frames_per_clip = 0;
  double elapsed_s = 0.0;             // training seconds when the step's gradients were ready
  std::map<std::string, double> terms;          // the loss terms, averaged over the ranks ("total" = the loss)
  nlohmann::json per_frame = nlohmann::json::array();  // per-frame diagnostics (logged steps)
  std::map<std::string, double> grad_norms;     // per stage (logged steps)
  bool stop_voted = false;            // some rank's hook voted to stop after this step (through the all-reduce)
  // Outcome.
  bool stop = false;                  // a hook stops training after this step
  std::string stop_reason;
  bool stopped_early = false;         // stopped before the last epoch ended
  int64_t epochs_completed = 0;
  double first_val_mae = -1;
  double last_val_mae = -1;
  int64_t last_val_step = -1;         // the step of the newest validation
  std::string last_checkpoint;
};

class TrainHook {
 public:
  virtual ~TrainHook() = default;
  virtual void BeforeTrain(TrainLoopState&) {}
  virtual void BeforeStep(TrainLoopState&) {}
  // This rank's wish to stop after the step, asked when its gradients are ready (state.elapsed_s set).
  virtual bool StopVote(const TrainLoopState&) const { return false; }
  // The step's loss terms are known (over all ranks); the optimiser has not stepped yet.
  virtual void AfterBackward(TrainLoopState&) {}
  virtual void AfterStep(TrainLoopState&) {}
  virtual void AfterEpoch(TrainLoopState&) {}
  virtual void AfterTrain(TrainLoopState&) {}
};

class TrainLoop {
 public:
  // `hooks` are called in this order at each point; they outlive the loop.
  explicit TrainLoop(std::vector<TrainHook*> hooks) : hooks_(std::move(hooks)) {}
  // Runs from state.progress (epoch, batch_in_epoch) to state.epochs or a stop. `start_epoch(epoch,
  // batches_done)` starts an epoch's data past the batches a resumed run already consumed; `step` runs one
  // optimiser step (calling StopVote and AfterBackward, see above) and returns false at the end of the epoch.
  void Run(TrainLoopState& state, const std::function<void(int64_t epoch, int64_t batches_done)>& start_epoch,
           const std::function<bool(TrainLoopState&)>& step);
  bool StopVote(const TrainLoopState& state) const;
  void AfterBackward(TrainLoopState& state);

 private:
  std::vector<TrainHook*> hooks_;
};

// Appends one JSON line and flushes, so a crash loses at most the line being written.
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

// Stops training on a NaN or infinite loss with a message naming the step and the last good checkpoint
// (`last_checkpoint` may not exist yet). Checkpoints themselves refuse non-finite weights.
void CheckFiniteLoss(double loss, int64_t step, int64_t epoch, const std::string& last_checkpoint);

}  // namespace rayfusion

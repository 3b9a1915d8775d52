// The training loop (after detectron2's TrainerBase + hooks and mmengine's runner): TrainLoop runs the
// epochs and steps and calls each TrainHook at fixed points; what happens around a step (checkpoints,
// validation, the log, limits, the NaN guard, the distributed check) is a hook of its own (train/hooks.h).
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
#include <string>
#include <vector>

#include "train/checkpoint.h"
#include "train/step_diagnostics.h"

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
  // Per frame of the clip (this rank's): its loss terms, whether it received a state, and its diagnostics
  // (logged steps only; the log hook formats them).
  std::vector<std::map<std::string, double>> frame_terms;
  std::vector<bool> frame_fused;
  std::vector<FrameDiagnostics> frame_diagnostics;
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

}  // namespace rayfusion

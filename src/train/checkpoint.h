// One checkpoint file holds everything a run needs to continue exactly: model weights, optimiser state,
// progress (epoch, step, best validation), the CPU RNG state and the resolved config. Written atomically
// (temporary file + rename), and never with non-finite weights.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

namespace rayfusion {

struct TrainingProgress {
  int64_t epoch = 0;            // epoch in progress (0-based)
  int64_t step = 0;             // optimiser steps done in total
  int64_t batch_in_epoch = 0;   // batches of `epoch` already consumed
  double best_val_mae = -1.0;   // best validation MAE so far (metres); < 0 = none yet
  double lr = 0.0;              // for information; the schedule recomputes it on resume
  double elapsed_s = 0.0;       // training wall time so far, seconds (across resumes; train.max_time_s counts it)
};

struct CheckpointInfo {
  std::string model_name;
  std::string config_yaml;
  TrainingProgress progress;
  bool has_averaged_weights = false;  // the file holds a weight average (train.ema_decay > 0)
  bool loaded_averaged = false;       // LoadCheckpoint put the averaged weights into the model
};

// Which weights LoadCheckpoint puts into the model: the trained ones (what training resumes from) or the
// average of the last steps' weights (train/weight_average.h) where the file has one, else the trained.
enum class CheckpointWeights { kTrained, kAveragedIfPresent };
// "averaged" | "trained" (eval.weights); anything else is an error listing them.
CheckpointWeights ParseCheckpointWeights(const std::string& name);

// Writes `path` atomically. `optimizer` may be null (an exported / weights-only checkpoint); `averaged`, the
// weight average of the same architecture, may be null (none kept). Throws, leaving any existing file
// untouched, if a parameter is NaN or infinite.
void SaveCheckpoint(const std::string& path, const torch::nn::Module& model, const std::string& model_name,
                    torch::optim::Optimizer* optimizer, const TrainingProgress& progress,
                    const std::string& config_yaml, const torch::nn::Module* averaged = nullptr);

// Loads weights strictly into `model`: every parameter and buffer must be present with the same shape,
// and the file must hold no others; otherwise the error lists the differing keys and shapes. Restores the
// optimiser (when given) and the CPU RNG state (when `restore_rng`). Truncated or foreign files give an
// error naming the file.
CheckpointInfo LoadCheckpoint(const std::string& path, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                              bool restore_rng, CheckpointWeights weights = CheckpointWeights::kTrained);

// Loads the file's weight average into `averaged` (strictly, as the model); false, loading nothing, when the
// file holds none.
bool LoadAveragedWeights(const std::string& path, torch::nn::Module& averaged);

// Reads only the metadata (model name, config, progress).
CheckpointInfo ReadCheckpointInfo(const std::string& path);

// True when every parameter of `model` is finite.
bool AllParametersFinite(const torch::nn::Module& model);

}  // namespace rayfusion

// The train layer's options (train.* and eval.weights) and their bindings, apart from the code that runs
// them: a small library on core alone, so that the config tree (config/config_tree.h) can sit below the
// train library and the tests of the lower layers link the tree without the trainer. The headers of the
// code that uses each struct (trainer.h, lr_schedule.h, clip_step.h, losses.h, distributed.h,
// checkpoint_model.h) include this one.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace rayfusion {

class Config;
class OptionBinder;

// The learning-rate schedule's keys (lr_schedule.h says what each kind does).
struct LrScheduleOptions {
  std::string kind = "multistep";          // multistep | cosine
  double base_lr = 1e-3;
  std::vector<int64_t> milestones_epochs = {10, 15, 20, 25};  // multistep
  double gamma = 0.5;                      // multistep: factor at each milestone
  double min_factor = 0.01;                // cosine: the final rate is base_lr * min_factor
  double decay_start = 0.0;                // cosine: share of the budget run at base_lr before the decay
  int64_t warmup_steps = 0;
  // train.lr, train.lr_schedule, train.lr_milestones, train.lr_gamma, train.lr_min_factor, train.lr_decay_start,
  // train.lr_warmup_steps (core/option_binder.h).
  void Bind(OptionBinder& b);
};

// How the clip step holds the clip's autograd graph (clip_step.h).
enum class Recompute { kNone, kFrame };
// "none" | "frame" (train.recompute); anything else is an error listing them.
Recompute ParseRecompute(const std::string& name);

struct ClipStepOptions {
  bool detach_state = false;           // train.detach_state
  Recompute recompute = Recompute::kNone;  // train.recompute
  bool has_refinement = true;          // the model has an SPN: its L1 term is part of the loss
  // Whether a clip's frames carry model.sample_accumulation's samples to the next frame (false: every training
  // frame sees its own samples only, as without accumulation, so a recipe can accumulate at inference alone).
  bool accumulate_samples = false;     // train.accumulate_samples
  // train.detach_state, train.recompute (core/option_binder.h).
  void Bind(OptionBinder& b);
};

struct TrainerOptions {
  int64_t epochs = 30;
  int64_t max_steps = 0;           // 0 = all epochs
  double max_time_s = 0;           // 0 = no limit; training seconds in all, a resumed run's earlier ones included
  double weight_decay = 1e-4;
  LrScheduleOptions schedule;      // train.lr (AdamW's rate, schedule.base_lr), train.lr_schedule and its keys
  ClipStepOptions clip_step;       // train.detach_state, train.recompute (how the clip's graph is held)
  double grad_clip_norm = 0;       // 0 = off
  double ema_decay = 0.995;        // weight average per step (train/weight_average.h); 0 = none kept
  int64_t log_every_steps = 10;
  int64_t val_every_steps = 200;   // 0 = only at the end
  int64_t val_max_frames = 50;     // 0 = whole split
  int64_t checkpoint_every_steps = 100;
  // train.* but train.batch_size (data/prefetch_loader.h), train.loss.* (LossWeights) and train.distributed.*
  // (core/option_binder.h).
  void Bind(OptionBinder& b);
};

// The weights of the paper's loss terms (losses.h).
struct LossWeights {
  double l1 = 1.0;      // on the regressed depth D_t
  double ce = 1.0;      // on P_t
  double spn_l1 = 1.0;  // on the refined depth D'_t (ignored when the model has no SPN)
  // train.loss.* (core/option_binder.h).
  void Bind(OptionBinder& b);
};

// The process group of distributed training (distributed.h).
struct DistributedOptions {
  int rank = 0;                           // RANK
  int world_size = 1;                     // WORLD_SIZE
  int local_rank = 0;                     // LOCAL_RANK (optional; for information)
  int local_world_size = 1;               // LOCAL_WORLD_SIZE: ranks on this host (splits the cores)
  std::string master_addr = "127.0.0.1";  // MASTER_ADDR: host of rank 0's TCPStore
  int master_port = 29500;                // MASTER_PORT
  double timeout_s = 60.0;                // train.distributed.timeout_s: rendezvous and collectives, seconds
  double main_wait_s = 3600.0;            // train.distributed.main_wait_s: waiting for rank 0's own work, seconds
  bool sync_batchnorm = true;             // train.distributed.sync_batchnorm: BatchNorm over the global batch

  // train.distributed.* (core/option_binder.h).
  void Bind(OptionBinder& b);
  // From RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT / LOCAL_RANK / LOCAL_WORLD_SIZE and the
  // train.distributed section. Unset WORLD_SIZE (or 1) = a single process. Missing or malformed values are
  // errors naming the variable.
  static DistributedOptions FromEnvironment(const Config& cfg);
};

// eval.weights (core/option_binder.h): which weights of a checkpoint eval, infer and export load
// (checkpoint_model.h).
struct CheckpointLoadOptions {
  std::string weights = "averaged";  // averaged | trained (train/checkpoint.h ParseCheckpointWeights)
  void Bind(OptionBinder& b);
};

// Declares train.* and eval.weights into the config tree (config/config_tree.h): TrainerOptions (with the
// schedule's and the clip step's keys), LossWeights, DistributedOptions and CheckpointLoadOptions.
void DeclareTrainOptions(OptionBinder& b);

}  // namespace rayfusion

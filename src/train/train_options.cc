#include "train/train_options.h"

#include <cerrno>
#include <cstdlib>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"

namespace rayfusion {

namespace {

// The integer value of environment variable `name`, or `fallback` when unset.
int EnvInt(const char* name, int fallback, int lo, int hi) {
  const char* v = std::getenv(name);
  if (v == nullptr) return fallback;
  char* end = nullptr;
  errno = 0;
  const long value = std::strtol(v, &end, 10);
  RAYFUSION_CHECK(*v != '\0' && end != nullptr && *end == '\0' && errno == 0 && value >= lo && value <= hi,
                  "environment variable ", name, "='", v, "' is not an integer in [", lo, ", ", hi, "]");
  return static_cast<int>(value);
}

}  // namespace

void LrScheduleOptions::Bind(OptionBinder& b) {
  b.Real("train.lr", &base_lr, "AdamW learning rate (paper: 1e-3)", 0.0, 10.0);
  b.Ints("train.lr_milestones", &milestones_epochs, "epochs at which the learning rate is multiplied by lr_gamma", 0, 1000000);
  b.Real("train.lr_gamma", &gamma, "learning-rate factor at each milestone (paper: 0.5)", 0.0, 1.0);
  b.Choice("train.lr_schedule", &kind,
           "multistep (paper: x lr_gamma at each of lr_milestones) | cosine (half a cosine from lr to lr * "
           "lr_min_factor over the run's budget: max_steps, epochs or max_time_s, whichever ends it first)",
           {"multistep", "cosine"});
  b.Real("train.lr_min_factor", &min_factor, "cosine schedule: the final rate as a fraction of train.lr", 0.0, 1.0);
  b.Real("train.lr_decay_start", &decay_start,
         "cosine schedule: share of the run's budget trained at train.lr before the cosine decay begins", 0.0, 0.999);
  b.Int("train.lr_warmup_steps", &warmup_steps, "linear ramp of the rate from lr / N to lr over the first N steps (0 = none)", 0, kUnbounded);
}

Recompute ParseRecompute(const std::string& name) {
  if (name == "none") return Recompute::kNone;
  if (name == "frame") return Recompute::kFrame;
  Fail("train.recompute '", name, "' unknown: none | frame");
}

void ClipStepOptions::Bind(OptionBinder& b) {
  b.Bool("train.detach_state", &detach_state, "detach the fused state between the frames of a clip (truncate backprop through time)");
  b.Bool("train.accumulate_samples", &accumulate_samples, "carry model.sample_accumulation's samples between a clip's frames (false: each frame's own)");
  b.Enum("train.recompute", &recompute,
         "with the state not detached: frame = keep only each frame's inputs and run it again in backward "
         "(the memory of about one frame for one more forward per frame) | none = keep the clip's graph "
         "(train/clip_step.h; a detached state always frees each frame's graph at once)",
         {{"none", Recompute::kNone}, {"frame", Recompute::kFrame}});
}

void TrainerOptions::Bind(OptionBinder& b) {
  b.Int("train.epochs", &epochs, "passes over the training clips", 1, 1000000);
  b.Int("train.max_steps", &max_steps, "stop after this many optimiser steps (0 = run all epochs)", 0, kUnbounded);
  b.Real("train.max_time_s", &max_time_s, "stop (with a checkpoint) after this wall time in seconds (0 = no limit)", 0.0, kUnbounded);
  b.Real("train.weight_decay", &weight_decay, "AdamW weight decay (paper: 1e-4)", 0.0, 10.0);
  schedule.Bind(b);
  b.Real("train.ema_decay", &ema_decay,
         "keep an exponential moving average of the weights with this decay per step (0 = off; 0.995 averages "
         "about the last 200 steps); saved in checkpoints as their averaged weights, which validation, best.pt "
         "and eval.weights=averaged use (README Real data: 32.4 -> 28.4 mm on the held-out frames of one run)",
         0.0, 0.99999);
  b.Real("train.grad_clip_norm", &grad_clip_norm, "clip the global gradient norm to this value (0 = off)", 0.0, kUnbounded);
  clip_step.Bind(b);
  b.Int("train.log_every_steps", &log_every_steps, "steps between progress lines / JSONL log records", 1, kUnbounded);
  b.Int("train.val_every_steps", &val_every_steps, "steps between validations (0 = only at the end)", 0, kUnbounded);
  b.Int("train.val_max_frames", &val_max_frames, "frames evaluated per validation (0 = whole split)", 0, kUnbounded);
  b.Int("train.checkpoint_every_steps", &checkpoint_every_steps, "steps between periodic checkpoints", 1, kUnbounded);
}

void LossWeights::Bind(OptionBinder& b) {
  b.Real("train.loss.l1_weight", &l1, "weight of L1 on the regressed depth D_t", 0.0, kUnbounded);
  b.Real("train.loss.ce_weight", &ce, "weight of the soft-label cross-entropy on P_t", 0.0, kUnbounded);
  b.Real("train.loss.spn_l1_weight", &spn_l1, "weight of L1 on the refined depth D'_t", 0.0, kUnbounded);
}

void DistributedOptions::Bind(OptionBinder& b) {
  // Distributed data-parallel training (rayfusion train --nproc N, or RANK / WORLD_SIZE / MASTER_ADDR /
  // MASTER_PORT in the environment) on c10d Gloo. train.batch_size stays the global batch: each rank takes
  // batch_size / world_size clips per step.
  b.Real("train.distributed.timeout_s", &timeout_s,
         "distributed: seconds a rank waits for the others (rendezvous and every collective) before failing", 1.0, kUnbounded);
  b.Real("train.distributed.main_wait_s", &main_wait_s,
         "distributed: seconds ranks > 0 wait for rank 0's validation and final checkpoint (rank 0 dying ends the "
         "wait at once)", 1.0, kUnbounded);
  b.Bool("train.distributed.sync_batchnorm", &sync_batchnorm,
         "distributed: BatchNorm statistics over the global batch (N ranks x b clips train like one process with "
         "N*b); false = per rank, saving one all-reduce per BatchNorm layer and pass");
}

DistributedOptions DistributedOptions::FromEnvironment(const Config& cfg) {
  DistributedOptions o = ReadOptions<DistributedOptions>(cfg);
  o.world_size = EnvInt("WORLD_SIZE", 1, 1, 65536);
  if (o.world_size == 1) return o;
  RAYFUSION_CHECK(std::getenv("RANK") != nullptr, "WORLD_SIZE=", o.world_size,
                  " is set but RANK is not: set RANK (0..", o.world_size - 1, ") for each process, or unset WORLD_SIZE");
  o.rank = EnvInt("RANK", 0, 0, o.world_size - 1);
  o.local_rank = EnvInt("LOCAL_RANK", o.rank, 0, 65535);
  o.local_world_size = EnvInt("LOCAL_WORLD_SIZE", 1, 1, 65536);
  const char* addr = std::getenv("MASTER_ADDR");
  RAYFUSION_CHECK(addr != nullptr && *addr != '\0', "WORLD_SIZE=", o.world_size,
                  " is set but MASTER_ADDR is not: set it to the host of rank 0 (127.0.0.1 on one machine)");
  o.master_addr = addr;
  RAYFUSION_CHECK(std::getenv("MASTER_PORT") != nullptr, "WORLD_SIZE=", o.world_size,
                  " is set but MASTER_PORT is not: set it to a free TCP port on rank 0's host");
  o.master_port = EnvInt("MASTER_PORT", 0, 1, 65535);
  return o;
}

void CheckpointLoadOptions::Bind(OptionBinder& b) {
  b.Choice("eval.weights", &weights,
           "weights eval, infer and export load from a checkpoint: averaged (the weight average of "
           "train.ema_decay where the checkpoint has one, else the trained weights) | trained",
           {"averaged", "trained"});
}

void DeclareTrainOptions(OptionBinder& b) {
  DeclareOptions<TrainerOptions>(b);
  DeclareOptions<LossWeights>(b);
  DeclareOptions<DistributedOptions>(b);
  DeclareOptions<CheckpointLoadOptions>(b);
}

}  // namespace rayfusion

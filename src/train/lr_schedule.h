// The learning-rate schedule. Stateless on purpose: the rate is recomputed from where training stands, so a
// resumed run gets exactly the rate of an uninterrupted one (torch::load of an optimiser does not restore its
// lr; see engineering notes).
//   multistep (paper): lr = base_lr * gamma^(number of milestones <= epoch), as PyTorch's MultiStepLR.
//   cosine: lr stays at base_lr until `decay_start` of the run's budget is done, then falls to
//     base_lr * min_factor along half a cosine (the budget: the fraction of train.max_steps / epochs /
//     train.max_time_s done, whichever ends the run first). A run bounded by CPU minutes (the real-data
//     recipe) ends on a small rate instead of wherever a milestone left it: with batch-1 noise the last steps
//     then average instead of jump. On real data the early rate decides when D_t starts to use the sparse
//     depth (README "Real data"): hence the flat start.
// Both ramp linearly from base_lr / warmup_steps to base_lr over the first warmup_steps steps.
#pragma once

#include <torch/torch.h>

#include "train/train_options.h"

namespace rayfusion {

// Where training stands.
struct SchedulePoint {
  int64_t epoch = 0;          // epoch in progress (0-based)
  int64_t step = 0;           // optimiser steps done before the one the rate is for
  double fraction_done = 0;   // of the run's budget, in [0, 1]
};

class LrSchedule {
 public:
  explicit LrSchedule(LrScheduleOptions options);
  double RateAt(const SchedulePoint& at) const;
  // Sets the rate of every parameter group of an Adam/AdamW/SGD optimiser; returns it.
  double Apply(torch::optim::Optimizer& optimizer, const SchedulePoint& at) const;

 private:
  LrScheduleOptions options_;
};

}  // namespace rayfusion

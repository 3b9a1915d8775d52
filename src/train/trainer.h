// Training from scratch: clips of T frames with the fused state carried through the clip and the loss
// summed over its frames; AdamW with the rate of train.lr_schedule (lr_schedule.h); periodic, `last` and best-on-validation
// checkpoints written atomically; exact resume from `last`; a progress line and a JSONL log. Run wires the data,
// model and optimiser and runs the clip step in a TrainLoop whose hooks (train/hooks.h) do the rest.
//
// Run folder layout:
//   RUN_DIR/config.yaml            the resolved config (with docs)
//   RUN_DIR/log.jsonl              one JSON record per logged step ("type": "train") and validation ("val")
//   RUN_DIR/checkpoints/last.pt    the newest checkpoint (resume point)
//   RUN_DIR/checkpoints/best.pt    the best validation MAE so far (of the averaged weights with train.ema_decay)
//   RUN_DIR/checkpoints/step_<N>.pt  periodic snapshots (the two newest are kept)
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "core/config.h"
#include "train/hooks.h"  // TrainLoop, its hooks and CheckFiniteLoss
#include "train/train_options.h"

namespace rayfusion {

class DistributedContext;

struct TrainSummary {
  int64_t steps = 0;                 // optimiser steps done in total (including before a resume)
  int64_t epochs_completed = 0;
  double first_val_mae = -1;         // metres (or the metric units); < 0 = no validation ran
  double last_val_mae = -1;
  double best_val_mae = -1;
  bool stopped_early = false;        // max_steps or max_time_s reached before the last epoch
  std::string last_checkpoint;
};

class Trainer {
 public:
  // `cfg` is the resolved config. With `resume`, training continues from RUN_DIR/checkpoints/last.pt.
  // With `distributed` (a world of N ranks, train/distributed.h), this process is one data-parallel rank:
  // it trains on its shard of every global batch of train.batch_size clips, gradients are averaged over
  // the ranks, and rank 0 alone writes the run folder (config, log, checkpoints) and validates. Every rank
  // reads RUN_DIR/checkpoints/last.pt on resume (one machine, or a folder every host sees).
  Trainer(Config cfg, std::string run_dir, bool resume, DistributedContext* distributed = nullptr);
  TrainSummary Run();

 private:
  Config cfg_;
  std::string run_dir_;
  bool resume_;
  DistributedContext* distributed_;
};

// The config a resumed run uses: RUN_DIR/config.yaml, then `overrides`.
Config LoadRunConfig(const std::string& run_dir, const std::vector<std::string>& overrides);

}  // namespace rayfusion

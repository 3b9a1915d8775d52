// Training-step benchmark (`rayfusion bench --train-step`, scripts/bench.sh): the wall time and peak
// memory of one optimiser step on a clip, as the trainer runs it (forward over T frames carrying the
// state, the paper's losses, backward through the clip, AdamW), on synthetic frames.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "bench/model_benchmark.h"

namespace rayfusion {

struct TrainStepBenchmarkOptions : BenchmarkSetup {
  int64_t height_px = 240;           // training crop height, pixels
  int64_t width_px = 320;            // training crop width, pixels
  int64_t clip_length = 3;           // T (data.clip.length)
  int64_t batch_size = 1;            // clips per step (train.batch_size)
  int64_t steps = 2;                 // timed steps
  int64_t warmup_steps = 1;          // untimed steps before them
  bool detach_state = false;         // train.detach_state: each frame back-propagated at once
  std::string recompute = "none";    // train.recompute: none | frame
  bool cpu_training_kernels = true;  // system.cpu_training_kernels: false = LibTorch's ops throughout
};

struct TrainStepBenchmarkResult {
  TrainStepBenchmarkOptions options;
  int64_t parameters = 0;
  std::vector<double> step_ms;  // timed steps, in order
  double median_ms = 0.0;
  double peak_rss_mib = 0.0;    // of the whole process, after the run
  // Median over the timed steps of each phase, ms: forward (the model over the clip), loss, backward,
  // optimizer (AdamW's step plus zero_grad).
  std::map<std::string, double> phase_ms;
  // With options.profile:
  double profiled_step_ms = 0.0;
  std::vector<ProfiledOp> top_ops;    // by self time
  std::vector<OpCall> slowest_calls;  // the profile_top_ops single calls with the most self time
  std::string ToJson() const;
};

TrainStepBenchmarkResult RunTrainStepBenchmark(const TrainStepBenchmarkOptions& options);

}  // namespace rayfusion

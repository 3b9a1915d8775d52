#include "bench/train_step_benchmark.h"

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <chrono>
#include <map>
#include <vector>

#include "bench/model_benchmark.h"
#include "bench/op_profile.h"
#include "core/config.h"
#include "core/option_binder.h"
#include "core/system_info.h"
#include "geometry/depth_planes.h"
#include "models/model_registry.h"
#include "train/clip_step.h"
#include "train/losses.h"
#include "train/train_options.h"

namespace rayfusion {

std::string TrainStepBenchmarkResult::ToJson() const {
  const TrainStepBenchmarkOptions& o = options;
  nlohmann::json j = {{"variant", o.variant},         {"height_px", o.height_px},   {"width_px", o.width_px},
                      {"num_planes", o.num_planes},
                      {"clip_length", o.clip_length}, {"batch_size", o.batch_size}, {"threads", at::get_num_threads()},
                      {"cpu_allocator", o.cpu_allocator}, {"cpu_training_kernels", o.cpu_training_kernels},
                      {"precision", o.precision}, {"detach_state", o.detach_state}, {"recompute", o.recompute},
                      {"parameters", parameters}, {"step_ms", step_ms},
                      {"median_ms", median_ms},       {"peak_rss_mib", peak_rss_mib},
                      {"phase_ms", phase_ms}};
  if (o.profile) {
    j.update(ProfileJson(top_ops, slowest_calls));
    j["profiled_step_ms"] = profiled_step_ms;
  }
  return j.dump();
}

TrainStepBenchmarkResult RunTrainStepBenchmark(const TrainStepBenchmarkOptions& options) {
  Config cfg =
      BenchmarkModelConfig(options.threads, options.cpu_allocator, options.variant, options.num_planes, options.precision);
  cfg.Set("system.cpu_training_kernels", options.cpu_training_kernels);
  DepthVideoModel model = BuildModel(cfg);
  model->train();
  TrainStepBenchmarkResult result;
  result.options = options;
  const auto counts = model->ParameterCounts();
  result.parameters = counts.at("total");
  const bool has_refinement = counts.count("refinement") && counts.at("refinement") > 0;
  const TrainerOptions train = ReadOptions<TrainerOptions>(cfg);
  torch::optim::AdamW optimizer(model->parameters(),
                                torch::optim::AdamWOptions(train.schedule.base_lr).weight_decay(train.weight_decay));
  const DepthPlanes planes = DepthPlanes::FromConfig(cfg);
  RayFusionLoss loss(planes, ReadOptions<LossWeights>(cfg));

  torch::manual_seed(0);
  const int64_t B = options.batch_size, H = options.height_px, W = options.width_px;
  const double d_min = planes.depth_min_m(), d_max = planes.depth_max_m();
  const torch::Tensor K = BenchmarkIntrinsics(B, H, W);
  using Clock = std::chrono::steady_clock;
  const auto ms_since = [](Clock::time_point t) {
    return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
  };
  // One optimiser step on a fresh synthetic clip; the phases' times in ms.
  const auto run_step = [&](int64_t step) {
    torch::manual_seed(static_cast<uint64_t>(step));
    std::vector<StepInput> clip(static_cast<size_t>(options.clip_length));
    std::vector<torch::Tensor> gts;
    for (int64_t t = 0; t < options.clip_length; ++t) {
      StepInput& in = clip[static_cast<size_t>(t)];
      in.rgb = torch::rand({B, 3, H, W});
      gts.push_back(torch::rand({B, 1, H, W}) * (0.8 * (d_max - d_min)) + d_min + 0.1 * (d_max - d_min));
      in.sparse_depth_m = torch::where(torch::rand({B, 1, H, W}) < 0.01, gts.back(), torch::zeros_like(gts.back()));
      in.K = K;
      in.cam_to_world = torch::eye(4).unsqueeze(0).repeat({B, 1, 1});
      in.cam_to_world.index_put_({torch::indexing::Slice(), 0, 3}, 0.02 * static_cast<double>(t));
    }
    Clock::time_point start = Clock::now();
    optimizer.zero_grad();
    const double zero_grad_ms = ms_since(start);
    ClipStepOptions clip_options;
    clip_options.detach_state = options.detach_state;
    clip_options.recompute = ParseRecompute(options.recompute);
    clip_options.has_refinement = has_refinement;
    std::map<std::string, double> phases =
        ForwardBackwardClip(*model, *loss, planes, clip, gts, clip_options).phase_ms;
    phases["optimizer"] = zero_grad_ms;
    start = Clock::now();
    optimizer.step();
    phases["optimizer"] += ms_since(start);
    return phases;
  };
  std::map<std::string, std::vector<double>> phase_times;
  for (int64_t s = 0; s < options.warmup_steps + options.steps; ++s) {
    const auto start = Clock::now();
    const std::map<std::string, double> phases = run_step(s);
    const double ms = ms_since(start);
    if (s < options.warmup_steps) continue;
    result.step_ms.push_back(ms);
    for (const auto& [phase, t] : phases) phase_times[phase].push_back(t);
  }
  for (const auto& [phase, times] : phase_times) result.phase_ms[phase] = Median(times);
  if (options.profile) {
    OpProfile profile;
    const auto start = Clock::now();
    (void)run_step(options.warmup_steps + options.steps);
    result.profiled_step_ms = ms_since(start);
    profile.Stop();
    SummarizeProfile(profile, options.profile_top_ops, &result.top_ops, &result.slowest_calls);
  }
  result.median_ms = Median(result.step_ms);
  result.peak_rss_mib = PeakResidentMemoryMiB();
  return result;
}

}  // namespace rayfusion

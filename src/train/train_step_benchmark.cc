#include "train/train_step_benchmark.h"

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <chrono>

#include "core/config.h"
#include "core/system_info.h"
#include "geometry/depth_planes.h"
#include "models/model_benchmark.h"
#include "models/model_registry.h"
#include "train/losses.h"

namespace rayfusion {

std::string TrainStepBenchmarkResult::ToJson() const {
  const TrainStepBenchmarkOptions& o = options;
  nlohmann::json j = {{"variant", o.variant},         {"height_px", o.height_px},   {"width_px", o.width_px},
                      {"clip_length", o.clip_length}, {"batch_size", o.batch_size}, {"threads", at::get_num_threads()},
                      {"cpu_allocator", o.cpu_allocator}, {"parameters", parameters}, {"step_ms", step_ms},
                      {"median_ms", median_ms},       {"peak_rss_mib", peak_rss_mib}};
  return j.dump();
}

TrainStepBenchmarkResult RunTrainStepBenchmark(const TrainStepBenchmarkOptions& options) {
  Config cfg = BenchmarkConfig(options.threads, options.cpu_allocator);
  cfg.Set("model.name", options.variant);
  DepthVideoModel model = BuildModel(cfg);
  model->train();
  TrainStepBenchmarkResult result;
  result.options = options;
  const auto counts = model->ParameterCounts();
  result.parameters = counts.at("total");
  const bool has_refinement = counts.count("refinement") && counts.at("refinement") > 0;
  torch::optim::AdamW optimizer(model->parameters(), torch::optim::AdamWOptions(cfg.GetDouble("train.lr"))
                                                         .weight_decay(cfg.GetDouble("train.weight_decay")));
  RayFusionLoss loss(DepthPlanes::FromConfig(cfg), LossWeights::FromConfig(cfg));

  torch::manual_seed(0);
  const int64_t B = options.batch_size, H = options.height_px, W = options.width_px;
  const double d_min = cfg.GetDouble("model.depth_min_m"), d_max = cfg.GetDouble("model.depth_max_m");
  const torch::Tensor K = BenchmarkIntrinsics(B, H, W);
  for (int64_t s = 0; s < options.warmup_steps + options.steps; ++s) {
    const auto start = std::chrono::steady_clock::now();
    optimizer.zero_grad();
    FusionState state;
    torch::Tensor total;
    for (int64_t t = 0; t < options.clip_length; ++t) {
      StepInput in;
      in.rgb = torch::rand({B, 3, H, W});
      const torch::Tensor gt = torch::rand({B, 1, H, W}) * (0.8 * (d_max - d_min)) + d_min + 0.1 * (d_max - d_min);
      in.sparse_depth_m = torch::where(torch::rand({B, 1, H, W}) < 0.01, gt, torch::zeros_like(gt));
      in.K = K;
      in.cam_to_world = torch::eye(4).unsqueeze(0).repeat({B, 1, 1});
      in.cam_to_world.index_put_({torch::indexing::Slice(), 0, 3}, 0.02 * static_cast<double>(t));
      StepOutput out = model->Step(in, state);
      const torch::Tensor frame_loss =
          loss->forward(out.coarse_depth_m, out.depth_m, out.probabilities, gt, has_refinement).total;
      total = total.defined() ? total + frame_loss : frame_loss;
      state = out.state;
    }
    total.backward();
    optimizer.step();
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    if (s >= options.warmup_steps) result.step_ms.push_back(ms);
  }
  result.median_ms = Median(result.step_ms);
  result.peak_rss_mib = PeakResidentMemoryMiB();
  return result;
}

}  // namespace rayfusion

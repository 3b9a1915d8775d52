#include "models/model_benchmark.h"

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <thread>

#include "core/config.h"
#include "core/system_info.h"
#include "models/model_registry.h"
#include "models/rayfusion_model.h"

namespace rayfusion {

namespace {
double MedianOf(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double NowMs() {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void SetThreads(int threads) {
  if (threads > 0) at::set_num_threads(threads);
  else at::set_num_threads(static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
}
}  // namespace

std::string ModelBenchmarkResult::ToJson() const {
  nlohmann::json j = {{"variant", variant},     {"height_px", height_px},   {"width_px", width_px},
                      {"threads", threads},     {"parameters", parameters}, {"frame_ms", frame_ms},
                      {"median_ms", median_ms}, {"peak_rss_mib", peak_rss_mib}, {"stage_ms", stage_ms}};
  return j.dump();
}

ModelBenchmarkResult RunModelBenchmark(const ModelBenchmarkOptions& options) {
  SetThreads(options.threads);
  Config cfg = Config::Defaults();
  cfg.Set("model.name", options.variant);
  DepthVideoModel model = BuildModel(cfg);
  model->eval();
  ModelBenchmarkResult result;
  result.variant = options.variant;
  result.height_px = options.height_px;
  result.width_px = options.width_px;
  result.threads = at::get_num_threads();
  result.parameters = model->ParameterCounts().at("total");

  torch::manual_seed(0);
  const int64_t H = options.height_px, W = options.width_px;
  const double d_max = cfg.GetDouble("model.depth_max_m");
  const torch::Tensor K = torch::tensor({0.9 * W, 0.0, 0.5 * (W - 1), 0.0, 0.9 * W, 0.5 * (H - 1), 0.0, 0.0, 1.0},
                                        torch::kFloat32)
                              .view({1, 3, 3});
  c10::InferenceMode inference;
  FusionState state;
  for (int64_t f = 0; f < options.warmup_frames + options.frames; ++f) {
    StepInput in;
    in.rgb = torch::rand({1, 3, H, W});
    const torch::Tensor keep = torch::rand({1, 1, H, W}) < 0.01;
    in.sparse_depth_m = torch::where(keep, torch::rand({1, 1, H, W}) * (0.8 * d_max) + 0.1, torch::zeros({1, 1, H, W}));
    in.K = K;
    in.cam_to_world = torch::eye(4).unsqueeze(0);
    in.cam_to_world.index_put_({0, 0, 3}, 0.02 * static_cast<double>(f));
    const double start = NowMs();
    StepOutput out = model->Step(in, state);
    const double elapsed = NowMs() - start;
    state = out.state;
    if (f >= options.warmup_frames) result.frame_ms.push_back(elapsed);
    if (auto* rf = dynamic_cast<RayFusionModelImpl*>(model.get())) result.stage_ms = rf->LastStageTimesMs();
  }
  result.median_ms = MedianOf(result.frame_ms);
  result.peak_rss_mib = PeakResidentMemoryMiB();
  return result;
}

std::string AttentionMemoryResult::ToJson() const {
  nlohmann::json j = {{"volume_h", volume_h},
                      {"volume_w", volume_w},
                      {"planes", planes},
                      {"channels", channels},
                      {"heads", heads},
                      {"per_ray_score_bytes", per_ray_score_bytes},
                      {"whole_volume_score_bytes", whole_volume_score_bytes},
                      {"per_ray_rss_delta_mib", per_ray_rss_delta_mib},
                      {"whole_volume_rss_delta_mib", whole_volume_rss_delta_mib},
                      {"per_ray_ms", per_ray_ms},
                      {"whole_volume_ms", whole_volume_ms}};
  return j.dump();
}

AttentionMemoryResult MeasureAttentionMemory(int64_t volume_h, int64_t volume_w, int64_t planes, int64_t channels,
                                             int64_t heads, int threads) {
  SetThreads(threads);
  c10::InferenceMode inference;
  AttentionMemoryResult r;
  r.volume_h = volume_h;
  r.volume_w = volume_w;
  r.planes = planes;
  r.channels = channels;
  r.heads = heads;
  const int64_t rays = volume_h * volume_w, dh = channels / heads;
  torch::manual_seed(0);
  // The same projected tokens for both: Q, K as (groups, heads, tokens, dh).
  const torch::Tensor tokens = torch::randn({rays, planes, heads, dh}).transpose(1, 2).contiguous();
  const double scale = 1.0 / std::sqrt(static_cast<double>(dh));
  // Warm-up: the first matmul of a process pays one-off initialisation.
  (void)torch::matmul(tokens.narrow(0, 0, 1), tokens.narrow(0, 0, 1).transpose(-2, -1));
  {
    const double rss0 = ResidentMemoryMiB();
    const double start = NowMs();
    torch::Tensor scores = torch::softmax(torch::matmul(tokens, tokens.transpose(-2, -1)) * scale, -1);
    torch::Tensor out = torch::matmul(scores, tokens);
    r.per_ray_ms = NowMs() - start;
    r.per_ray_score_bytes = scores.numel() * static_cast<int64_t>(scores.element_size());
    r.per_ray_rss_delta_mib = ResidentMemoryMiB() - rss0;
  }
  {
    // All D h w tokens of the volume in one sequence: 1 x heads x (D h w) x dh.
    const torch::Tensor whole = tokens.permute({1, 0, 2, 3}).reshape({1, heads, rays * planes, dh});
    const double rss0 = ResidentMemoryMiB();
    const double start = NowMs();
    torch::Tensor scores = torch::softmax(torch::matmul(whole, whole.transpose(-2, -1)) * scale, -1);
    torch::Tensor out = torch::matmul(scores, whole);
    r.whole_volume_ms = NowMs() - start;
    r.whole_volume_score_bytes = scores.numel() * static_cast<int64_t>(scores.element_size());
    r.whole_volume_rss_delta_mib = ResidentMemoryMiB() - rss0;
  }
  return r;
}

}  // namespace rayfusion

#include "bench/model_benchmark.h"

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "bench/op_profile.h"
#include "config/config_tree.h"
#include "core/config.h"
#include "core/cpu_allocator.h"
#include "core/option_binder.h"
#include "core/system_info.h"
#include "models/kernels/attention.h"
#include "models/model_registry.h"
#include "models/rayfusion_model.h"

namespace rayfusion {

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

namespace {

double NowMs() {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

void ApplyBenchmarkSystem(Config& cfg, int threads, const std::string& cpu_allocator) {
  cfg.Set("system.threads", static_cast<int64_t>(threads));
  cfg.Set("system.cpu_allocator", cpu_allocator);
  ApplySystemConfig(cfg);
}

Config BenchmarkConfig(int threads, const std::string& cpu_allocator) {
  Config cfg = DefaultConfig();
  ApplyBenchmarkSystem(cfg, threads, cpu_allocator);
  return cfg;
}

Config BenchmarkModelConfig(int threads, const std::string& cpu_allocator, const std::string& variant, int64_t num_planes,
                            const std::string& precision) {
  Config cfg = BenchmarkConfig(threads, cpu_allocator);
  cfg.Set("model.name", variant);
  cfg.Set("model.num_planes", num_planes);
  cfg.Set("system.precision", precision);
  return cfg;
}

torch::Tensor BenchmarkIntrinsics(int64_t batch, int64_t H, int64_t W) {
  return torch::tensor({0.9 * W, 0.0, 0.5 * (W - 1), 0.0, 0.9 * W, 0.5 * (H - 1), 0.0, 0.0, 1.0}, torch::kFloat32)
      .view({1, 3, 3})
      .expand({batch, 3, 3})
      .contiguous();
}

void SummarizeProfile(const OpProfile& profile, int64_t top, std::vector<ProfiledOp>* top_ops,
                      std::vector<OpCall>* slowest_calls) {
  top_ops->clear();
  for (const auto& [name, s] : profile.ops()) top_ops->push_back({name, s.calls, s.self_ms, s.flops * 1e-9});
  std::sort(top_ops->begin(), top_ops->end(), [](const ProfiledOp& a, const ProfiledOp& b) { return a.self_ms > b.self_ms; });
  if (static_cast<int64_t>(top_ops->size()) > top) top_ops->resize(static_cast<size_t>(top));
  *slowest_calls = profile.SlowestCalls(static_cast<size_t>(top));
}

nlohmann::json ProfileJson(const std::vector<ProfiledOp>& top_ops, const std::vector<OpCall>& slowest_calls) {
  nlohmann::json ops = nlohmann::json::array(), calls = nlohmann::json::array();
  for (const ProfiledOp& op : top_ops)
    ops.push_back({{"name", op.name}, {"calls", op.calls}, {"self_ms", op.self_ms}, {"gflop", op.gflop}});
  for (const OpCall& c : slowest_calls)
    calls.push_back({{"name", c.name}, {"caller", c.caller}, {"input_sizes", c.input_sizes}, {"self_ms", c.self_ms}});
  return {{"top_ops", ops}, {"slowest_calls", calls}};
}

// The JSON of the results: one key a member, named as the member (nlohmann::json sorts the keys).
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE(ModelBenchmarkResult, variant, height_px, width_px, num_planes, threads, cpu_allocator,
                                   precision, parameters, frame_ms, median_ms, peak_rss_mib, tensor_peak_mib, stage_ms)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE(AttentionMemoryResult, volume_h, volume_w, planes, channels, heads, per_ray_score_bytes,
                                   whole_volume_score_bytes, whole_volume_ran, per_ray_rss_delta_mib,
                                   whole_volume_rss_delta_mib, per_ray_ms, per_ray_kernel_ms, whole_volume_ms)

std::string ModelBenchmarkResult::ToJson() const {
  nlohmann::json j = *this;  // the profile's keys only with a profile
  if (!top_ops.empty()) {
    j.update(ProfileJson(top_ops, slowest_calls));
    j["counted_gflop"] = counted_gflop;
    j["achieved_gflops"] = achieved_gflops;
    j["profiled_frame_ms"] = profiled_frame_ms;
  }
  return j.dump();
}

ModelBenchmarkResult RunModelBenchmark(const ModelBenchmarkOptions& options) {
  const Config cfg =
      BenchmarkModelConfig(options.threads, options.cpu_allocator, options.variant, options.num_planes, options.precision);
  DepthVideoModel model = BuildModel(cfg);
  model->eval();
  ModelBenchmarkResult result;
  result.variant = options.variant;
  result.height_px = options.height_px;
  result.width_px = options.width_px;
  result.num_planes = options.num_planes;
  result.threads = at::get_num_threads();
  result.cpu_allocator = options.cpu_allocator;
  result.precision = options.precision;
  result.parameters = model->ParameterCounts().at("total");

  torch::manual_seed(0);
  const int64_t H = options.height_px, W = options.width_px;
  const double d_max = ReadOptions<DepthPlaneOptions>(cfg).depth_max_m;
  const torch::Tensor K = BenchmarkIntrinsics(1, H, W);
  c10::InferenceMode inference;
  FusionState state;
  auto frame_input = [&](int64_t f) {
    StepInput in;
    in.rgb = torch::rand({1, 3, H, W});
    const torch::Tensor keep = torch::rand({1, 1, H, W}) < 0.01;
    in.sparse_depth_m = torch::where(keep, torch::rand({1, 1, H, W}) * (0.8 * d_max) + 0.1, torch::zeros({1, 1, H, W}));
    in.K = K;
    in.cam_to_world = torch::eye(4).unsqueeze(0);
    in.cam_to_world.index_put_({0, 0, 3}, 0.02 * static_cast<double>(f));
    return in;
  };
  std::map<std::string, std::vector<double>> stage_ms;
  const int64_t timed_end = options.warmup_frames + options.frames;
  for (int64_t f = 0; f < timed_end; ++f) {
    const StepInput in = frame_input(f);
    const double start = NowMs();
    StepOutput out = model->Step(in, state);
    const double elapsed = NowMs() - start;
    state = out.state;
    if (f < options.warmup_frames) continue;
    result.frame_ms.push_back(elapsed);
    if (auto* rf = dynamic_cast<RayFusionModelImpl*>(model.get()))
      for (const auto& [stage, ms] : rf->LastStageTimesMs()) stage_ms[stage].push_back(ms);
  }
  result.median_ms = Median(result.frame_ms);
  for (const auto& [stage, times] : stage_ms) result.stage_ms[stage] = Median(times);
  result.peak_rss_mib = PeakResidentMemoryMiB();
  if (CachingCpuAllocatorInstalled())
    result.tensor_peak_mib = static_cast<double>(GetCachingCpuAllocatorStats().peak_live_bytes) / 1048576.0;
  if (options.profile) {
    const StepInput in = frame_input(timed_end);
    OpProfile profile;
    const double start = NowMs();
    (void)model->Step(in, state);
    result.profiled_frame_ms = NowMs() - start;
    profile.Stop();
    result.counted_gflop = profile.TotalFlops() * 1e-9;
    result.achieved_gflops = result.counted_gflop / std::max(result.median_ms * 1e-3, 1e-9);
    SummarizeProfile(profile, options.profile_top_ops, &result.top_ops, &result.slowest_calls);
  }
  return result;
}

std::string SgemmResult::ToJson() const {
  return nlohmann::json({{"n", n}, {"threads", threads}, {"gflops", gflops}}).dump();
}

SgemmResult MeasureSgemm(int threads, int64_t n, int repeats) {
  BenchmarkConfig(threads, "default");
  c10::InferenceMode inference;
  const torch::Tensor a = torch::randn({n, n}), b = torch::randn({n, n});
  torch::Tensor c = torch::mm(a, b);  // warm-up: first-call initialisation, pages of c
  double best_ms = 1e300;
  for (int r = 0; r < repeats; ++r) {
    const double start = NowMs();
    torch::mm_out(c, a, b);
    best_ms = std::min(best_ms, NowMs() - start);
  }
  SgemmResult result;
  result.n = n;
  result.threads = at::get_num_threads();
  result.gflops = 2.0 * static_cast<double>(n) * n * n / (best_ms * 1e-3) * 1e-9;
  return result;
}

std::string AttentionMemoryResult::ToJson() const { return nlohmann::json(*this).dump(); }

namespace {

struct MaterialisedAttention {
  double ms = 0.0;
  int64_t score_bytes = 0;
  double rss_delta_mib = 0.0;  // resident memory while the scores and the output are alive, minus before
};

// Self-attention of `tokens` (..., tokens, dh) with its score tensor materialised, as torch ops run it.
MaterialisedAttention RunMaterialisedAttention(const torch::Tensor& tokens, double scale) {
  MaterialisedAttention m;
  const double rss0 = ResidentMemoryMiB();
  const double start = NowMs();
  torch::Tensor scores = torch::softmax(torch::matmul(tokens, tokens.transpose(-2, -1)) * scale, -1);
  torch::Tensor out = torch::matmul(scores, tokens);
  m.ms = NowMs() - start;
  m.score_bytes = scores.numel() * static_cast<int64_t>(scores.element_size());
  m.rss_delta_mib = ResidentMemoryMiB() - rss0;
  return m;
}

}  // namespace

AttentionMemoryResult MeasureAttentionMemory(int64_t volume_h, int64_t volume_w, int64_t planes, int64_t channels,
                                             int64_t heads, int threads, double whole_volume_limit_mib) {
  BenchmarkConfig(threads, "caching");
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
  const MaterialisedAttention per_ray = RunMaterialisedAttention(tokens, scale);
  r.per_ray_ms = per_ray.ms;
  r.per_ray_score_bytes = per_ray.score_bytes;
  r.per_ray_rss_delta_mib = per_ray.rss_delta_mib;
  {
    // The inference kernel the model runs without gradients: no score tensor at all.
    torch::NoGradGuard no_grad;
    const torch::Tensor q =
        tokens.transpose(1, 2).reshape({rays, planes, channels}).transpose(0, 1).unsqueeze(0).contiguous();
    // Second call timed: the first pays the page faults of its output.
    for (int call = 0; call < 2; ++call) {
      const double start = NowMs();
      const torch::Tensor out = kernels::RayAttentionCore(q, q, q, {}, heads, scale);
      r.per_ray_kernel_ms = NowMs() - start;
    }
  }
  const double tokens_total = static_cast<double>(rays) * static_cast<double>(planes);
  r.whole_volume_score_bytes = static_cast<int64_t>(heads * tokens_total * tokens_total * sizeof(float));
  if (r.whole_volume_score_bytes / 1048576.0 <= whole_volume_limit_mib) {
    r.whole_volume_ran = true;
    // All D h w tokens of the volume in one sequence: 1 x heads x (D h w) x dh.
    const torch::Tensor whole = tokens.permute({1, 0, 2, 3}).reshape({1, heads, rays * planes, dh});
    const MaterialisedAttention volume = RunMaterialisedAttention(whole, scale);
    r.whole_volume_ms = volume.ms;
    r.whole_volume_score_bytes = volume.score_bytes;
    r.whole_volume_rss_delta_mib = volume.rss_delta_mib;
  }
  return r;
}

}  // namespace rayfusion

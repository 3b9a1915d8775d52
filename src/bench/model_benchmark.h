// The model benchmark (`rayfusion bench`, scripts/bench.sh): per-frame forward time, peak memory, stage
// times, per-op profile and achieved GFLOP/s of a registered variant on synthetic frames carrying the
// fused state; the machine's sgemm rate; and the memory of per-ray against whole-volume attention.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "bench/op_profile.h"
#include "core/config.h"

#include <nlohmann/json_fwd.hpp>

namespace rayfusion {

// Median of timings (mean of the middle two for an even count; 0 for none).
double Median(std::vector<double> values);

// Sets system.threads and system.cpu_allocator of `cfg` and applies them (ApplySystemConfig), exactly as the
// executables set them: every benchmark starts so.
void ApplyBenchmarkSystem(Config& cfg, int threads, const std::string& cpu_allocator);
// The whole tree of defaults (config/config_tree.h's DefaultConfig, as every run starts from) with
// ApplyBenchmarkSystem.
Config BenchmarkConfig(int threads, const std::string& cpu_allocator);
// BenchmarkConfig with the model under test: model.name = `variant`, model.num_planes and system.precision.
Config BenchmarkModelConfig(int threads, const std::string& cpu_allocator, const std::string& variant, int64_t num_planes,
                            const std::string& precision);

// B x 3 x 3 intrinsics of the benchmarks' synthetic camera for H x W frames (fx = fy = 0.9 W, centred).
torch::Tensor BenchmarkIntrinsics(int64_t batch, int64_t height_px, int64_t width_px);

// What the inference and the training-step measurements share (the flags `rayfusion bench` gives both).
struct BenchmarkSetup {
  std::string variant = "rayfusion";
  int64_t num_planes = 16;                // D (model.num_planes)
  int threads = 0;                        // intra-op threads (0 = all cores)
  std::string cpu_allocator = "caching";  // system.cpu_allocator: caching | default
  std::string precision = "fp32";         // system.precision: fp32 | bf16
  bool profile = false;                   // one more frame (step) under OpProfile: per-op times and FLOPs
  int64_t profile_top_ops = 12;           // ops and single calls listed, by self time
};

struct ModelBenchmarkOptions : BenchmarkSetup {
  int64_t height_px = 384;
  int64_t width_px = 512;
  int64_t frames = 3;         // timed frames, each carrying the state of the previous one
  int64_t warmup_frames = 1;  // untimed frames before them
};

struct ProfiledOp {
  std::string name;
  int64_t calls = 0;
  double self_ms = 0.0;
  double gflop = 0.0;
};

// The `top` ops with the most self time and the `top` slowest single calls of a stopped profile.
void SummarizeProfile(const OpProfile& profile, int64_t top, std::vector<ProfiledOp>* top_ops,
                      std::vector<OpCall>* slowest_calls);
// {"top_ops": [...], "slowest_calls": [...]} as the benchmarks' JSON reports them.
nlohmann::json ProfileJson(const std::vector<ProfiledOp>& top_ops, const std::vector<OpCall>& slowest_calls);

struct ModelBenchmarkResult {
  std::string variant;
  int64_t height_px = 0;
  int64_t width_px = 0;
  int64_t num_planes = 0;
  int threads = 0;
  std::string cpu_allocator;
  std::string precision;
  int64_t parameters = 0;
  std::vector<double> frame_ms;            // timed frames, in order
  double median_ms = 0.0;
  double peak_rss_mib = 0.0;               // of the whole process, after the run
  double tensor_peak_mib = 0.0;            // caching allocator: peak of live large (>= 128 KiB) blocks
  std::map<std::string, double> stage_ms;  // per stage, median over the timed frames
  // With options.profile:
  double counted_gflop = 0.0;              // conv / matmul / attention FLOPs of one frame (op_profile.h)
  double achieved_gflops = 0.0;            // counted_gflop / median frame time
  double profiled_frame_ms = 0.0;          // the profiled frame (profiling adds a little overhead)
  std::vector<ProfiledOp> top_ops;         // by self time
  std::vector<OpCall> slowest_calls;       // the profile_top_ops single calls with the most self time
  std::string ToJson() const;
};

// Builds the variant from the default config, eval mode, under InferenceMode, on random RGB with ~1 %
// sparse samples and a camera moving 2 cm per frame.
ModelBenchmarkResult RunModelBenchmark(const ModelBenchmarkOptions& options);

struct SgemmResult {
  int64_t n = 0;
  int threads = 0;
  double gflops = 0.0;  // best of the repeats
  std::string ToJson() const;
};

// The machine's single-precision matrix-multiply rate: the best of `repeats` n x n x n torch::mm.
SgemmResult MeasureSgemm(int threads, int64_t n = 2048, int repeats = 5);

struct AttentionMemoryResult {
  int64_t volume_h = 0, volume_w = 0, planes = 0, channels = 0, heads = 0;
  int64_t per_ray_score_bytes = 0;       // N x heads x D x D floats, measured from the tensor
  int64_t whole_volume_score_bytes = 0;  // 1 x heads x (D h w) x (D h w) floats (from the tensor, or computed)
  bool whole_volume_ran = false;         // false: its scores would exceed the memory limit, not run
  double per_ray_rss_delta_mib = 0.0;    // resident memory while the scores are alive, minus before
  double whole_volume_rss_delta_mib = 0.0;
  double per_ray_ms = 0.0;         // torch ops (as in training), scores materialised
  double per_ray_kernel_ms = 0.0;  // the inference kernel (kernels/attention.h), no score tensor
  double whole_volume_ms = 0.0;
  std::string ToJson() const;
};

// Attention over a B = 1 volume of D planes at h x w (the 1/4 grid), C channels: per ray (tokens = the D
// planes of one pixel) against whole volume (all D h w tokens attend to each other). The whole-volume
// case runs only while its score tensor stays under `whole_volume_limit_mib`.
AttentionMemoryResult MeasureAttentionMemory(int64_t volume_h, int64_t volume_w, int64_t planes, int64_t channels,
                                             int64_t heads, int threads, double whole_volume_limit_mib = 4096.0);

}  // namespace rayfusion

// The model benchmark (apps/bench_model.cc): per-frame forward time of a registered variant on synthetic
// frames carrying the fused state, and the memory of per-ray against whole-volume attention.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace rayfusion {

struct ModelBenchmarkOptions {
  std::string variant = "rayfusion";
  int64_t height_px = 384;
  int64_t width_px = 512;
  int64_t frames = 3;         // timed frames, each carrying the state of the previous one
  int64_t warmup_frames = 1;  // untimed frames before them
  int threads = 0;            // intra-op threads (0 = all cores)
};

struct ModelBenchmarkResult {
  std::string variant;
  int64_t height_px = 0;
  int64_t width_px = 0;
  int threads = 0;
  int64_t parameters = 0;
  std::vector<double> frame_ms;  // timed frames, in order
  double median_ms = 0.0;
  double peak_rss_mib = 0.0;     // of the whole process, after the run
  std::map<std::string, double> stage_ms;  // per stage, last timed frame
  std::string ToJson() const;
};

// Builds the variant from the default config, eval mode, under InferenceMode, on random RGB with ~1 %
// sparse samples and a camera moving 2 cm per frame.
ModelBenchmarkResult RunModelBenchmark(const ModelBenchmarkOptions& options);

struct AttentionMemoryResult {
  int64_t volume_h = 0, volume_w = 0, planes = 0, channels = 0, heads = 0;
  int64_t per_ray_score_bytes = 0;       // N x heads x D x D floats, measured from the tensor
  int64_t whole_volume_score_bytes = 0;  // 1 x heads x (D h w) x (D h w) floats, measured from the tensor
  double per_ray_rss_delta_mib = 0.0;    // resident memory while the scores are alive, minus before
  double whole_volume_rss_delta_mib = 0.0;
  double per_ray_ms = 0.0;
  double whole_volume_ms = 0.0;
  std::string ToJson() const;
};

// Attention over a B = 1 volume of D planes at h x w (the 1/4 grid), C channels: per ray (tokens = the D
// planes of one pixel) against whole volume (all D h w tokens attend to each other).
AttentionMemoryResult MeasureAttentionMemory(int64_t volume_h, int64_t volume_w, int64_t planes, int64_t channels,
                                             int64_t heads, int threads);

}  // namespace rayfusion

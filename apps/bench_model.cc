// rayfusion_bench_model: per-frame forward time and peak RSS of a model variant on synthetic frames, or
// (--attention-memory) the memory of per-ray against whole-volume attention. See scripts/bench_model.sh.
#include <cstdlib>
#include <iostream>
#include <string>

#include "core/error.h"
#include "models/model_benchmark.h"

namespace {
void Usage() {
  std::cout << "usage: rayfusion_bench_model [--variant NAME] [--height H] [--width W] [--frames N]\n"
               "                             [--threads T] [--json] [--attention-memory]\n"
               "  --attention-memory: compare per-ray and whole-volume attention on an H/4 x W/4 volume\n"
               "                      (default 64 x 64 input), D = 16, C = 32, 4 heads\n";
}

int64_t ParseInt(const std::string& flag, const char* value) {
  char* end = nullptr;
  const long long v = std::strtoll(value, &end, 10);
  RAYFUSION_CHECK(end && *end == '\0' && v > 0, "flag ", flag, ": expected a positive integer, got '", value, "'");
  return v;
}
}  // namespace

int main(int argc, char** argv) {
  try {
    rayfusion::ModelBenchmarkOptions options;
    bool json = false, attention = false, size_given = false;
    for (int i = 1; i < argc; ++i) {
      const std::string flag = argv[i];
      auto next = [&]() -> const char* {
        RAYFUSION_CHECK(i + 1 < argc, "flag ", flag, " needs a value");
        return argv[++i];
      };
      if (flag == "--variant") options.variant = next();
      else if (flag == "--height") options.height_px = ParseInt(flag, next()), size_given = true;
      else if (flag == "--width") options.width_px = ParseInt(flag, next()), size_given = true;
      else if (flag == "--frames") options.frames = ParseInt(flag, next());
      else if (flag == "--threads") options.threads = static_cast<int>(ParseInt(flag, next()));
      else if (flag == "--json") json = true;
      else if (flag == "--attention-memory") attention = true;
      else if (flag == "--help" || flag == "-h") { Usage(); return 0; }
      else rayfusion::Fail("unknown flag '", flag, "' (see --help)");
    }
    if (attention) {
      const int64_t H = size_given ? options.height_px : 64, W = size_given ? options.width_px : 64;
      const auto r = rayfusion::MeasureAttentionMemory(H / 4, W / 4, 16, 32, 4, options.threads);
      if (json) {
        std::cout << r.ToJson() << "\n";
      } else {
        std::cout << "attention on a " << r.volume_h << " x " << r.volume_w << " x " << r.planes << " volume, C "
                  << r.channels << ", " << r.heads << " heads\n"
                  << "  per-ray:      scores " << r.per_ray_score_bytes / 1048576.0 << " MiB, RSS delta "
                  << r.per_ray_rss_delta_mib << " MiB, " << r.per_ray_ms << " ms\n"
                  << "  whole-volume: scores " << r.whole_volume_score_bytes / 1048576.0 << " MiB, RSS delta "
                  << r.whole_volume_rss_delta_mib << " MiB, " << r.whole_volume_ms << " ms\n";
      }
      return 0;
    }
    const auto r = rayfusion::RunModelBenchmark(options);
    if (json) {
      std::cout << r.ToJson() << "\n";
    } else {
      std::cout << r.variant << " " << r.height_px << "x" << r.width_px << " threads " << r.threads << ": median "
                << r.median_ms << " ms/frame over " << r.frame_ms.size() << " frames, peak RSS " << r.peak_rss_mib
                << " MiB, " << r.parameters << " parameters\n";
      for (const auto& [stage, ms] : r.stage_ms) std::cout << "  " << stage << ": " << ms << " ms\n";
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "rayfusion_bench_model: " << e.what() << "\n";
    return 1;
  }
}

// rayfusion_bench_model: the benchmarks behind scripts/bench.sh. One measurement per process, so that the
// peak resident memory is that of the measurement alone:
//   (default)            per-frame inference time, peak RSS and stage times of a variant
//   --profile            ... plus per-op self times, counted GFLOP and achieved GFLOP/s
//   --train-step         time and peak RSS of one training step on a clip
//   --sgemm              the machine's sgemm GFLOP/s
//   --attention-memory   per-ray against whole-volume attention on an H/4 x W/4 x D volume
#include <cstdlib>
#include <iostream>
#include <string>

#include "core/error.h"
#include "models/model_benchmark.h"
#include "train/train_step_benchmark.h"

namespace {
void Usage() {
  std::cout << "usage: rayfusion_bench_model [--variant NAME] [--height H] [--width W] [--planes D] [--frames N]\n"
               "                             [--threads T] [--allocator caching|default] [--json]\n"
               "                             [--profile | --train-step [--clip T] [--batch B] | --sgemm |\n"
               "                              --attention-memory]\n"
               "  --profile:          also per-op self times, counted GFLOP and achieved GFLOP/s of one frame\n"
               "  --train-step:       time one optimiser step on a clip of T frames (default 3) of B clips (1)\n"
               "  --sgemm:            the sgemm rate of this machine (2048^3 torch::mm)\n"
               "  --attention-memory: per-ray against whole-volume attention on an H/4 x W/4 x D volume\n"
               "                      (default 64 x 64 input), C = 32, 4 heads\n";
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
    rayfusion::TrainStepBenchmarkOptions train;
    bool json = false, attention = false, size_given = false, train_step = false, sgemm = false;
    for (int i = 1; i < argc; ++i) {
      const std::string flag = argv[i];
      auto next = [&]() -> const char* {
        RAYFUSION_CHECK(i + 1 < argc, "flag ", flag, " needs a value");
        return argv[++i];
      };
      if (flag == "--variant") options.variant = next();
      else if (flag == "--height") options.height_px = ParseInt(flag, next()), size_given = true;
      else if (flag == "--width") options.width_px = ParseInt(flag, next()), size_given = true;
      else if (flag == "--planes") options.num_planes = ParseInt(flag, next());
      else if (flag == "--frames") options.frames = ParseInt(flag, next());
      else if (flag == "--threads") options.threads = static_cast<int>(ParseInt(flag, next()));
      else if (flag == "--allocator") options.cpu_allocator = next();
      else if (flag == "--clip") train.clip_length = ParseInt(flag, next());
      else if (flag == "--batch") train.batch_size = ParseInt(flag, next());
      else if (flag == "--json") json = true;
      else if (flag == "--profile") options.profile = true;
      else if (flag == "--train-step") train_step = true;
      else if (flag == "--sgemm") sgemm = true;
      else if (flag == "--attention-memory") attention = true;
      else if (flag == "--help" || flag == "-h") { Usage(); return 0; }
      else rayfusion::Fail("unknown flag '", flag, "' (see --help)");
    }
    RAYFUSION_CHECK(options.cpu_allocator == "caching" || options.cpu_allocator == "default",
                    "flag --allocator: expected caching or default, got '", options.cpu_allocator, "'");
    if (sgemm) {
      // Threads as the model runs them; the default allocator is enough for three big matrices.
      const auto r = rayfusion::MeasureSgemm(options.threads);
      if (json) std::cout << r.ToJson() << "\n";
      else std::cout << "sgemm " << r.n << "^3, " << r.threads << " threads: " << r.gflops << " GFLOP/s\n";
      return 0;
    }
    if (attention) {
      const int64_t H = size_given ? options.height_px : 64, W = size_given ? options.width_px : 64;
      const auto r = rayfusion::MeasureAttentionMemory(H / 4, W / 4, options.num_planes, 32, 4, options.threads);
      if (json) {
        std::cout << r.ToJson() << "\n";
      } else {
        std::cout << "attention on a " << r.volume_h << " x " << r.volume_w << " x " << r.planes << " volume, C "
                  << r.channels << ", " << r.heads << " heads\n"
                  << "  per-ray:      scores " << r.per_ray_score_bytes / 1048576.0 << " MiB, RSS delta "
                  << r.per_ray_rss_delta_mib << " MiB, " << r.per_ray_ms << " ms (torch ops), "
                  << r.per_ray_kernel_ms << " ms (inference kernel)\n"
                  << "  whole-volume: scores " << r.whole_volume_score_bytes / 1048576.0 << " MiB, ";
        if (r.whole_volume_ran)
          std::cout << "RSS delta " << r.whole_volume_rss_delta_mib << " MiB, " << r.whole_volume_ms << " ms\n";
        else
          std::cout << "not run (does not fit the memory limit)\n";
      }
      return 0;
    }
    if (train_step) {
      train.variant = options.variant;
      if (size_given) train.height_px = options.height_px, train.width_px = options.width_px;
      train.threads = options.threads;
      train.cpu_allocator = options.cpu_allocator;
      const auto r = rayfusion::RunTrainStepBenchmark(train);
      if (json) std::cout << r.ToJson() << "\n";
      else
        std::cout << r.options.variant << " training step, clip " << r.options.clip_length << " x batch "
                  << r.options.batch_size << " at " << r.options.height_px << "x" << r.options.width_px << ": median "
                  << r.median_ms << " ms/step, peak RSS " << r.peak_rss_mib << " MiB\n";
      return 0;
    }
    const auto r = rayfusion::RunModelBenchmark(options);
    if (json) {
      std::cout << r.ToJson() << "\n";
    } else {
      std::cout << r.variant << " " << r.height_px << "x" << r.width_px << " D " << r.num_planes << " threads "
                << r.threads << " allocator " << r.cpu_allocator << ": median " << r.median_ms << " ms/frame over "
                << r.frame_ms.size() << " frames, peak RSS " << r.peak_rss_mib << " MiB (tensors "
                << r.tensor_peak_mib << " MiB), " << r.parameters << " parameters\n";
      for (const auto& [stage, ms] : r.stage_ms) std::cout << "  " << stage << ": " << ms << " ms\n";
      if (options.profile) {
        std::cout << "  counted " << r.counted_gflop << " GFLOP/frame, " << r.achieved_gflops << " GFLOP/s\n";
        for (const auto& op : r.top_ops)
          std::cout << "    " << op.name << ": " << op.calls << " calls, " << op.self_ms << " ms self, " << op.gflop
                    << " GFLOP\n";
      }
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "rayfusion_bench_model: " << e.what() << "\n";
    return 1;
  }
}

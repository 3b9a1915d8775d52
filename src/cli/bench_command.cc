// `rayfusion bench`: the benchmarks behind scripts/bench.sh, one measurement per call so that the peak
// resident memory is that of the measurement alone (in the same binary users run infer and eval with):
//   (default)            per-frame inference time, peak RSS and stage times of a variant
//   --profile            ... plus per-op self times, the slowest single calls, counted GFLOP and GFLOP/s
//   --train-step         time, phases and peak RSS of one training step on a clip (--profile: its ops)
//   --sgemm              the machine's sgemm GFLOP/s
//   --attention-memory   per-ray against whole-volume attention on an H/4 x W/4 x D volume
#include <iostream>

#include "bench/model_benchmark.h"
#include "bench/train_step_benchmark.h"
#include "cli/command.h"
#include "core/error.h"

namespace rayfusion::cli {

namespace {

struct BenchFlags {
  ModelBenchmarkOptions model;
  TrainStepBenchmarkOptions train;
  bool json = false, profile = false, train_step = false, sgemm = false, attention = false;
  int64_t height_px = 0, width_px = 0;  // 0 = each measurement's default size
};

void PrintProfile(const std::vector<ProfiledOp>& top_ops, const std::vector<OpCall>& slowest_calls) {
  for (const auto& op : top_ops)
    std::cout << "    " << op.name << ": " << op.calls << " calls, " << op.self_ms << " ms self, " << op.gflop << " GFLOP\n";
  std::cout << "  slowest calls:\n";
  for (const auto& c : slowest_calls) {
    std::cout << "    " << c.self_ms << " ms " << c.name << (c.caller.empty() ? "" : " in " + c.caller) << " (";
    const char* sep = "";
    for (const auto& sizes : c.input_sizes) {
      if (sizes.empty()) continue;
      std::cout << sep << c10::IntArrayRef(sizes);
      sep = " ";
    }
    std::cout << ")\n";
  }
}

void PrintModel(const ModelBenchmarkResult& r, bool profile) {
  std::cout << r.variant << " " << r.height_px << "x" << r.width_px << " D " << r.num_planes << " threads " << r.threads
            << " allocator " << r.cpu_allocator << " " << r.precision << ": median " << r.median_ms << " ms/frame over " << r.frame_ms.size()
            << " frames, peak RSS " << r.peak_rss_mib << " MiB (tensors " << r.tensor_peak_mib << " MiB), "
            << r.parameters << " parameters\n";
  for (const auto& [stage, ms] : r.stage_ms) std::cout << "  " << stage << ": " << ms << " ms\n";
  if (!profile) return;
  std::cout << "  counted " << r.counted_gflop << " GFLOP/frame, " << r.achieved_gflops << " GFLOP/s\n";
  PrintProfile(r.top_ops, r.slowest_calls);
}

void PrintAttention(const AttentionMemoryResult& r) {
  std::cout << "attention on a " << r.volume_h << " x " << r.volume_w << " x " << r.planes << " volume, C " << r.channels
            << ", " << r.heads << " heads\n"
            << "  per-ray:      scores " << r.per_ray_score_bytes / 1048576.0 << " MiB, RSS delta "
            << r.per_ray_rss_delta_mib << " MiB, " << r.per_ray_ms << " ms (torch ops), " << r.per_ray_kernel_ms
            << " ms (inference kernel)\n"
            << "  whole-volume: scores " << r.whole_volume_score_bytes / 1048576.0 << " MiB, ";
  if (r.whole_volume_ran)
    std::cout << "RSS delta " << r.whole_volume_rss_delta_mib << " MiB, " << r.whole_volume_ms << " ms\n";
  else
    std::cout << "not run (does not fit the memory limit)\n";
}

void RunBench(const BenchFlags& f) {
  RAYFUSION_CHECK(f.sgemm + f.attention + f.train_step <= 1 && !(f.profile && (f.sgemm || f.attention)),
                  "rayfusion bench: choose one of --train-step, --sgemm, --attention-memory (--profile goes with "
                  "the default measurement or --train-step)");
  const ModelBenchmarkOptions& m = f.model;
  RAYFUSION_CHECK(m.cpu_allocator == "caching" || m.cpu_allocator == "default",
                  "rayfusion bench: --allocator expects caching or default, got '", m.cpu_allocator, "'");
  const bool size_given = f.height_px > 0 || f.width_px > 0;
  RAYFUSION_CHECK(!size_given || (f.height_px > 0 && f.width_px > 0),
                  "rayfusion bench: give both --height and --width, got ", f.height_px, " x ", f.width_px);
  if (f.sgemm) {
    // Threads as the model runs them; the default allocator is enough for three big matrices.
    const SgemmResult r = MeasureSgemm(m.threads);
    if (f.json) std::cout << r.ToJson() << "\n";
    else std::cout << "sgemm " << r.n << "^3, " << r.threads << " threads: " << r.gflops << " GFLOP/s\n";
    return;
  }
  if (f.attention) {
    const int64_t H = size_given ? f.height_px : 64, W = size_given ? f.width_px : 64;
    const AttentionMemoryResult r = MeasureAttentionMemory(H / 4, W / 4, m.num_planes, 32, 4, m.threads);
    if (f.json) std::cout << r.ToJson() << "\n";
    else PrintAttention(r);
    return;
  }
  if (f.train_step) {
    TrainStepBenchmarkOptions t = f.train;
    static_cast<BenchmarkSetup&>(t) = m;  // the shared flags (variant, planes, threads, allocator, precision, --top)
    t.profile = f.profile;
    if (size_given) t.height_px = f.height_px, t.width_px = f.width_px;
    t.steps = m.frames;
    const TrainStepBenchmarkResult r = RunTrainStepBenchmark(t);
    if (f.json) {
      std::cout << r.ToJson() << "\n";
      return;
    }
    std::cout << r.options.variant << " training step, clip " << r.options.clip_length << " x batch "
              << r.options.batch_size << " at " << r.options.height_px << "x" << r.options.width_px << ": median "
              << r.median_ms << " ms/step in " << r.options.precision << ", peak RSS " << r.peak_rss_mib << " MiB"
              << (r.options.cpu_training_kernels ? "" : " (LibTorch ops only)") << "\n";
    for (const auto& [phase, ms] : r.phase_ms) std::cout << "  " << phase << ": " << ms << " ms\n";
    if (!f.profile) return;
    std::cout << "  profiled step " << r.profiled_step_ms << " ms; ops by self time:\n";
    PrintProfile(r.top_ops, r.slowest_calls);
    return;
  }
  ModelBenchmarkOptions options = m;
  options.profile = f.profile;
  if (size_given) options.height_px = f.height_px, options.width_px = f.width_px;
  const ModelBenchmarkResult r = RunModelBenchmark(options);
  if (f.json) std::cout << r.ToJson() << "\n";
  else PrintModel(r, f.profile);
}

}  // namespace

void AddBenchCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "bench", "Benchmark speed and memory on synthetic frames: one measurement per call (scripts/bench.sh runs them all)");
  auto f = std::make_shared<BenchFlags>();
  cmd->add_option("--variant", f->model.variant, "registered model variant (the registries in `rayfusion info`)");
  cmd->add_option("--height", f->height_px, "frame height, pixels (default 384; 64 for --attention-memory)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--width", f->width_px, "frame width, pixels (default 512; 64 for --attention-memory)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--planes", f->model.num_planes, "depth planes D")->check(CLI::PositiveNumber);
  cmd->add_option("--frames", f->model.frames, "frames (--train-step: steps) timed after the warm-up (the median is reported)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--threads", f->model.threads, "intra-op threads")->check(CLI::PositiveNumber);
  cmd->add_option("--allocator", f->model.cpu_allocator, "CPU allocator: caching | default");
  cmd->add_option("--precision", f->model.precision, "convolutions and linears in fp32 | bf16 | auto (system.precision)")
      ->check(CLI::IsMember({"fp32", "bf16", "auto"}));
  cmd->add_flag("--json", f->json, "one JSON object instead of text");
  cmd->add_flag("--profile", f->profile,
                "also per-op self times, the slowest single calls, counted GFLOP and achieved GFLOP/s of one frame "
                "(with --train-step: of one more step, forward and backward)");
  cmd->add_option("--top", f->model.profile_top_ops, "--profile: ops and single calls listed (default 12)")
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--train-step", f->train_step, "time one optimiser step on a clip instead");
  cmd->add_option("--clip", f->train.clip_length, "--train-step: frames per clip")->check(CLI::PositiveNumber);
  cmd->add_option("--batch", f->train.batch_size, "--train-step: clips per step")->check(CLI::PositiveNumber);
  cmd->add_flag("--detach-state", f->train.detach_state, "--train-step: the state detached between frames (train.detach_state)");
  cmd->add_option("--recompute", f->train.recompute, "--train-step: none | frame (train.recompute)")
      ->check(CLI::IsMember({"none", "frame"}));
  cmd->add_flag("--torch-ops{false}", f->train.cpu_training_kernels,
                "--train-step: LibTorch's ops throughout, without our CPU kernels (system.cpu_training_kernels=false)");
  cmd->add_flag("--sgemm", f->sgemm, "the machine's sgemm rate (2048^3 torch::mm) instead");
  cmd->add_flag("--attention-memory", f->attention,
                "per-ray against whole-volume attention on an H/4 x W/4 x D volume (C = 32, 4 heads) instead");
  cmd->callback([f]() { RunBench(*f); });
}

}  // namespace rayfusion::cli

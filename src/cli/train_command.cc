// `rayfusion train`: trains any registered model on any registered dataset (src/train/trainer.h), in one
// process or data-parallel over several (--nproc N here, or RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT
// set per process for several hosts; src/train/distributed.h).
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <thread>

#include "cli/command.h"
#include "config/config_tree.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "core/system_info.h"
#include "data/prefetch_loader.h"
#include "train/checkpoint.h"
#include "train/distributed.h"
#include "train/launcher.h"
#include "train/trainer.h"

namespace rayfusion::cli {

namespace {

// --more-seconds / --more-steps: the run's budget extended beyond what its last checkpoint has done. Without
// them a resumed run whose budget is spent says so: resuming it trains nothing more.
void ExtendResumedBudget(Config& cfg, const std::string& run_dir, double more_seconds, int64_t more_steps) {
  const std::string last = (std::filesystem::path(run_dir) / "checkpoints" / "last.pt").string();
  if (!std::filesystem::exists(last)) return;  // the trainer names what is missing
  const TrainingProgress done = ReadCheckpointInfo(last).progress;
  if (more_seconds > 0) {
    cfg.Set("train.max_time_s", done.elapsed_s + more_seconds, "--more-seconds");
    spdlog::info("{}: {:.0f} s trained; train.max_time_s = {:.0f} ({:.0f} s more)", run_dir, done.elapsed_s,
                 done.elapsed_s + more_seconds, more_seconds);
  }
  if (more_steps > 0) {
    cfg.Set("train.max_steps", done.step + more_steps, "--more-steps");
    spdlog::info("{}: {} steps trained; train.max_steps = {} ({} more)", run_dir, done.step, done.step + more_steps,
                 more_steps);
  }
  const double max_time_s = cfg.GetDouble("train.max_time_s");
  const int64_t max_steps = cfg.GetInt("train.max_steps");
  if ((max_time_s > 0 && done.elapsed_s >= max_time_s) || (max_steps > 0 && done.step >= max_steps))
    spdlog::warn("{}: already trained its budget ({} steps, {:.0f} s; train.max_steps = {}, train.max_time_s = {:.0f}): "
                 "resuming trains nothing more; add --more-seconds S or --more-steps N to train on",
                 run_dir, done.step, done.elapsed_s, max_steps, max_time_s);
}

}  // namespace

void AddTrainCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("train", "Train a model on a dataset (resumable; see docs/training.md)");
  auto options = std::make_shared<ConfigOptions>();
  auto output = std::make_shared<std::string>();
  auto resume = std::make_shared<std::string>();
  auto nproc = std::make_shared<int>(1);
  auto more_seconds = std::make_shared<double>(0.0);
  auto more_steps = std::make_shared<int64_t>(0);
  AddConfigOptions(cmd, options.get());
  cmd->add_option("-o,--output", *output, "run folder to create (config.yaml, log.jsonl, checkpoints/)");
  cmd->add_option("--resume", *resume, "run folder to continue from its checkpoints/last.pt (uses its config.yaml)");
  cmd->add_option("--more-seconds", *more_seconds,
                  "with --resume: train this many seconds more than the run has (train.max_time_s = its elapsed "
                  "training time + S); a finished run otherwise trains nothing more")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--more-steps", *more_steps,
                  "with --resume: train this many steps more than the run has (train.max_steps = its steps + N)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--nproc", *nproc,
                  "data-parallel ranks to start on this machine (Gloo on 127.0.0.1; train.batch_size is split "
                  "over them); for several hosts set RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT instead")
      ->check(CLI::Range(1, 1024));
  cmd->callback([options, output, resume, nproc, more_seconds, more_steps]() {
    RAYFUSION_CHECK(output->empty() != resume->empty(), "rayfusion train: give exactly one of --output RUN_DIR or --resume RUN_DIR");
    Config cfg = resume->empty() ? LoadConfig(options->config_file, options->overrides)
                                 : LoadRunConfig(*resume, options->overrides);
    RAYFUSION_CHECK(resume->empty() || options->config_file.empty(),
                    "rayfusion train --resume uses the run's own config.yaml; pass changes as key=value overrides, not --config");
    RAYFUSION_CHECK(!resume->empty() || (*more_seconds == 0 && *more_steps == 0),
                    "rayfusion train: --more-seconds / --more-steps continue a run: use them with --resume RUN_DIR");
    if (!resume->empty()) ExtendResumedBudget(cfg, *resume, *more_seconds, *more_steps);
    ApplySystemConfig(cfg);

    if (*nproc > 1) {
      RAYFUSION_CHECK(std::getenv("WORLD_SIZE") == nullptr, "rayfusion train --nproc ", *nproc,
                      ": WORLD_SIZE is already set in the environment; use one or the other");
      RAYFUSION_CHECK(DistributedAvailable(), "rayfusion train --nproc ", *nproc,
                      ": this binary was built without Gloo: install libgloo-dev and reconfigure with "
                      "-DRAYFUSION_WITH_DISTRIBUTED=ON");
      const int64_t batch = ReadOptions<PrefetchLoaderOptions>(cfg).batch_size;
      RAYFUSION_CHECK(batch % *nproc == 0, "train.batch_size = ", batch, " (the global batch) does not divide over --nproc ",
                      *nproc, " ranks: use a multiple of ", *nproc);
      LocalLaunchOptions launch;
      launch.nproc = *nproc;
      launch.grace_s = ReadOptions<DistributedOptions>(cfg).timeout_s;
      launch.args = {"train"};
      if (!options->config_file.empty()) launch.args.insert(launch.args.end(), {"--config", options->config_file});
      if (resume->empty()) launch.args.insert(launch.args.end(), {"--output", *output});
      else launch.args.insert(launch.args.end(), {"--resume", *resume});
      launch.args.insert(launch.args.end(), options->overrides.begin(), options->overrides.end());
      // The budget as extended above, the same for every rank.
      for (const char* key : {"train.max_time_s", "train.max_steps"})
        if (cfg.Entry(key).source.rfind("--more", 0) == 0) launch.args.push_back(std::string(key) + "=" + cfg.ToYamlValue(key));
      LaunchLocalRanks(launch);  // rank 0 prints the summary
      return;
    }

    const DistributedOptions dist_options = DistributedOptions::FromEnvironment(cfg);
    if (dist_options.world_size > 1) {
      // All cores by default means this host's share of them: the ranks on one host would fight for them.
      if (ReadOptions<SystemOptions>(cfg).threads == 0) {
        const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
        at::set_num_threads(std::max(1, cores / dist_options.local_world_size));
      }
      // Rank 0 reports progress; the others only warnings and errors.
      if (dist_options.rank > 0 && spdlog::get_level() < spdlog::level::warn) spdlog::set_level(spdlog::level::warn);
    }
    DistributedContext dist(dist_options);
    Trainer trainer(cfg, resume->empty() ? *output : *resume, !resume->empty(), &dist);
    const TrainSummary s = trainer.Run();
    if (!dist.is_main()) return;
    std::cout << "steps: " << s.steps << "\nfirst_val_mae: " << s.first_val_mae << "\nlast_val_mae: " << s.last_val_mae
              << "\nbest_val_mae: " << s.best_val_mae << "\nlast_checkpoint: " << s.last_checkpoint << "\n";
  });
}

}  // namespace rayfusion::cli

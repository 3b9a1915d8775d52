// `rayfusion train`: trains any registered model on any registered dataset (src/train/trainer.h), in one
// process or data-parallel over several (--nproc N here, or RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT
// set per process for several hosts; src/train/distributed.h).
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <cstdlib>
#include <iostream>
#include <thread>

#include "cli/command.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "core/system_info.h"
#include "data/prefetch_loader.h"
#include "train/distributed.h"
#include "train/config_tree.h"
#include "train/launcher.h"
#include "train/trainer.h"

namespace rayfusion::cli {

void AddTrainCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("train", "Train a model on a dataset (resumable; see README, 'Training')");
  auto options = std::make_shared<ConfigOptions>();
  auto output = std::make_shared<std::string>();
  auto resume = std::make_shared<std::string>();
  auto nproc = std::make_shared<int>(1);
  AddConfigOptions(cmd, options.get());
  cmd->add_option("-o,--output", *output, "run folder to create (config.yaml, log.jsonl, checkpoints/)");
  cmd->add_option("--resume", *resume, "run folder to continue from its checkpoints/last.pt (uses its config.yaml)");
  cmd->add_option("--nproc", *nproc,
                  "data-parallel ranks to start on this machine (Gloo on 127.0.0.1; train.batch_size is split "
                  "over them); for several hosts set RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT instead")
      ->check(CLI::Range(1, 1024));
  cmd->callback([options, output, resume, nproc]() {
    RAYFUSION_CHECK(output->empty() != resume->empty(), "rayfusion train: give exactly one of --output RUN_DIR or --resume RUN_DIR");
    Config cfg = resume->empty() ? LoadConfig(options->config_file, options->overrides)
                                 : LoadRunConfig(*resume, options->overrides);
    RAYFUSION_CHECK(resume->empty() || options->config_file.empty(),
                    "rayfusion train --resume uses the run's own config.yaml; pass changes as key=value overrides, not --config");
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

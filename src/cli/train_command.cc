// `rayfusion train`: trains any registered model on any registered dataset (src/train/trainer.h).
#include <spdlog/spdlog.h>

#include <iostream>

#include "cli/command.h"
#include "core/error.h"
#include "core/system_info.h"
#include "train/trainer.h"

namespace rayfusion::cli {

void AddTrainCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("train", "Train a model on a dataset (resumable; see README, 'Training')");
  auto options = std::make_shared<ConfigOptions>();
  auto output = std::make_shared<std::string>();
  auto resume = std::make_shared<std::string>();
  AddConfigOptions(cmd, options.get());
  cmd->add_option("-o,--output", *output, "run folder to create (config.yaml, log.jsonl, checkpoints/)");
  cmd->add_option("--resume", *resume, "run folder to continue from its checkpoints/last.pt (uses its config.yaml)");
  cmd->callback([options, output, resume]() {
    RAYFUSION_CHECK(output->empty() != resume->empty(), "rayfusion train: give exactly one of --output RUN_DIR or --resume RUN_DIR");
    Config cfg = resume->empty() ? Config::Load(options->config_file, options->overrides)
                                 : LoadRunConfig(*resume, options->overrides);
    RAYFUSION_CHECK(resume->empty() || options->config_file.empty(),
                    "rayfusion train --resume uses the run's own config.yaml; pass changes as key=value overrides, not --config");
    ApplySystemConfig(cfg);
    Trainer trainer(cfg, resume->empty() ? *output : *resume, !resume->empty());
    const TrainSummary s = trainer.Run();
    std::cout << "steps: " << s.steps << "\nfirst_val_mae: " << s.first_val_mae << "\nlast_val_mae: " << s.last_val_mae
              << "\nbest_val_mae: " << s.best_val_mae << "\nlast_checkpoint: " << s.last_checkpoint << "\n";
  });
}

}  // namespace rayfusion::cli

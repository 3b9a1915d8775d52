// `rayfusion generate`: renders the built-in synthetic RGB-D videos (procedural rooms) in the ScanNet
// export layout, resumably (complete scenes are skipped on a re-run with the same options).
#include <spdlog/spdlog.h>

#include <iostream>

#include "cli/command.h"
#include "core/option_binder.h"
#include "data/data_options.h"
#include "data/synthetic_generator.h"

namespace rayfusion::cli {

void AddGenerateCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "generate", "Render the built-in synthetic RGB-D videos (synthetic.* keys) in the ScanNet layout");
  auto options = std::make_shared<ConfigOptions>();
  auto output = std::make_shared<std::string>();
  AddConfigOptions(cmd, options.get());
  cmd->add_option("-o,--output", *output, "output folder (default: data.root of the config)");
  cmd->callback([options, output]() {
    const Config cfg = ResolveConfig(*options);
    const std::string dir = output->empty() ? ReadOptions<DataOptions>(cfg).root : *output;
    const SyntheticOptions synthetic = ReadOptions<SyntheticOptions>(cfg);
    spdlog::info("synthetic: {} train / {} val / {} test rooms of {} frames at {}x{} into {}",
                 synthetic.num_train_sequences, synthetic.num_val_sequences, synthetic.num_test_sequences,
                 synthetic.frames_per_sequence, synthetic.width_px, synthetic.height_px, dir);
    const SyntheticReport report = GenerateSyntheticDataset(synthetic, dir);
    std::cout << "generated " << report.frames_written << " frames in " << report.scenes_written << " scenes ("
              << report.scenes_skipped << " already complete) into " << dir << " in " << report.seconds << " s";
    if (report.frames_written > 0) std::cout << " (" << report.frames_written / report.seconds << " frames/s)";
    std::cout << "\n";
  });
}

}  // namespace rayfusion::cli

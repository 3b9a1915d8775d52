// `rayfusion export`: the per-frame step of a checkpoint as TorchScript for one input size, traced in C++
// (train/checkpoint_model.h, models/torchscript_export.h), with the size, planes, units and state shapes in
// the file's metadata.
#include <unistd.h>

#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/command.h"
#include "core/error.h"
#include "core/file_util.h"

namespace rayfusion::cli {

namespace fs = std::filesystem;

void AddExportCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("export", "Export the per-frame step of a checkpoint as TorchScript for one input size");
  auto options = std::make_shared<ConfigOptions>();
  auto checkpoint = std::make_shared<std::string>();
  auto output = std::make_shared<std::string>();
  auto height = std::make_shared<int64_t>(0);
  auto width = std::make_shared<int64_t>(0);
  auto batch = std::make_shared<int64_t>(1);
  AddConfigOptions(cmd, options.get());
  cmd->add_option("--checkpoint", *checkpoint, "trained checkpoint (its embedded config is the base when --config is omitted)")->required();
  cmd->add_option("--height", *height, "input height H in pixels (the export takes only this size)")->required();
  cmd->add_option("--width", *width, "input width W in pixels")->required();
  cmd->add_option("--batch", *batch, "frames per call (default 1)");
  cmd->add_option("-o,--output", *output, "TorchScript file to write, e.g. model.pt (written atomically)")->required();
  cmd->callback([=]() {
    // Cheap checks first: tracing a large input takes a while.
    RAYFUSION_CHECK(*height > 0 && *width > 0, "rayfusion export: --height and --width must be positive, got ", *height,
                    " x ", *width);
    RAYFUSION_CHECK(*batch > 0, "rayfusion export: --batch must be positive, got ", *batch);
    const fs::path out(*output);
    const fs::path folder = out.has_parent_path() ? out.parent_path() : fs::path(".");
    EnsureDirectory(folder);
    RAYFUSION_CHECK(::access(folder.c_str(), W_OK) == 0, "rayfusion export: output folder '", folder.string(),
                    "' is not writable");
    const Config cfg = ResolveConfigWithCheckpoint(*options, *checkpoint);
    const nlohmann::json summary = ExportCheckpointTorchScript(cfg, *checkpoint, {*height, *width, *batch}, out);
    std::cout << summary.dump(2) << "\n";
  });
}

}  // namespace rayfusion::cli

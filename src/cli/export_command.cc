// `rayfusion export`: the per-frame step of a checkpoint as TorchScript for one input size, traced in C++
// (models/torchscript_export.h), with the size, planes, units and state shapes in the file's metadata.
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/command.h"
#include "core/error.h"
#include "core/file_util.h"
#include "models/rayfusion_model.h"
#include "models/torchscript_export.h"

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
    Config cfg = ResolveConfigWithCheckpoint(*options, *checkpoint);
    if (cfg.GetString("system.device") != "cpu") {
      spdlog::warn("export: traced on the CPU (system.device = {} ignored); the file runs on the CPU",
                   cfg.GetString("system.device"));
      cfg.Set("system.device", std::string("cpu"), "rayfusion export");
    }
    DepthVideoModel model = LoadModelFromCheckpoint(cfg, *checkpoint);
    auto* rayfusion_model = dynamic_cast<RayFusionModelImpl*>(model.get());
    RAYFUSION_CHECK(rayfusion_model, "rayfusion export: model '", model->Name(), "' is not a RayFusionModel");
    const auto start = std::chrono::steady_clock::now();
    const TorchScriptMetadata metadata =
        ExportTorchScript(*rayfusion_model, {*height, *width, *batch}, cfg.ToYaml(false), out);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    nlohmann::json summary = nlohmann::json::parse(metadata.ToJson());
    summary["file"] = out.string();
    summary["file_bytes"] = static_cast<int64_t>(fs::file_size(out));
    summary["export_time_s"] = seconds;
    summary["checkpoint"] = *checkpoint;
    spdlog::info("export: wrote {} ({:.1f} MiB) in {:.1f} s", out.string(), summary["file_bytes"].get<double>() / (1 << 20),
                 seconds);
    std::cout << summary.dump(2) << "\n";
  });
}

}  // namespace rayfusion::cli

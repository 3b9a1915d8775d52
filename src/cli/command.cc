#include "cli/command.h"

#include <spdlog/spdlog.h>

#include <iostream>

#include "config/config_tree.h"
#include "core/error.h"
#include "core/system_info.h"

namespace rayfusion::cli {

namespace {
constexpr int kExitUsage = 2;
}  // namespace

void AddConfigOptions(CLI::App* cmd, ConfigOptions* options, bool config_required) {
  auto* opt = cmd->add_option("-c,--config", options->config_file,
                              "YAML config (may inherit others with _base_); defaults when omitted");
  if (config_required) opt->required();
  cmd->add_option("overrides", options->overrides,
                  "config overrides key.sub=value (e.g. model.num_planes=32 train.lr=5e-4)");
}

Config ResolveConfig(const ConfigOptions& options) {
  Config cfg = LoadConfig(options.config_file, options.overrides);
  ApplySystemConfig(cfg);
  return cfg;
}

Config ResolveConfigWithCheckpoint(const ConfigOptions& options, const std::string& checkpoint) {
  return rayfusion::ResolveConfigWithCheckpoint(options.config_file, options.overrides, checkpoint);
}

Config ResolveConfigWithEmbedded(const ConfigOptions& options, const std::string& embedded_yaml, const std::string& source) {
  return rayfusion::ResolveConfigWithEmbedded(options.config_file, options.overrides, embedded_yaml, source);
}

int RunCli(int argc, char** argv) {
  CLI::App app{"rayfusion: sparse depth video completion (RayFusion, ECCV 2024) on LibTorch"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string(GetSystemInfo().project_version));
  AddInfoCommand(app);
  AddDataCommand(app);
  AddGenerateCommand(app);
  AddTrainCommand(app);
  AddEvalCommand(app);
  AddReportCommand(app);
  AddInferCommand(app);
  AddExportCommand(app);
  AddBenchCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // Prints the message (or the help / version, which exit 0); CLI11's own codes vary by error kind.
    return app.exit(e) == 0 ? 0 : kExitUsage;
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

}  // namespace rayfusion::cli

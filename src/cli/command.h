// Shared pieces of the `rayfusion` subcommands: every command takes --config FILE and key.sub=value
// overrides, resolves the config the same way and applies the system section.
#pragma once

#include <CLI/CLI.hpp>

#include <string>
#include <vector>

#include "core/config.h"
#include "train/checkpoint_model.h"

namespace rayfusion::cli {

struct ConfigOptions {
  std::string config_file;
  std::vector<std::string> overrides;
};

// Adds --config and the positional key=value overrides to `cmd`.
void AddConfigOptions(CLI::App* cmd, ConfigOptions* options, bool config_required = false);

// Defaults + file + overrides, then ApplySystemConfig.
Config ResolveConfig(const ConfigOptions& options);

// The subcommands, one file each.
void AddInfoCommand(CLI::App& app);
void AddDataCommand(CLI::App& app);
void AddGenerateCommand(CLI::App& app);
void AddTrainCommand(CLI::App& app);
void AddEvalCommand(CLI::App& app);
void AddReportCommand(CLI::App& app);
void AddInferCommand(CLI::App& app);
void AddExportCommand(CLI::App& app);
void AddBenchCommand(CLI::App& app);

// The config of eval, infer and export from their flags (train/checkpoint_model.h): --config + overrides;
// without --config, the config embedded in the checkpoint (or export) + overrides.
Config ResolveConfigWithCheckpoint(const ConfigOptions& options, const std::string& checkpoint);
Config ResolveConfigWithEmbedded(const ConfigOptions& options, const std::string& embedded_yaml, const std::string& source);
using rayfusion::LoadModelFromCheckpoint;

// Entry point of the `rayfusion` binary: parses, runs, turns errors into messages and exit codes
// (0 success, 1 user error, 2 usage error).
int RunCli(int argc, char** argv);

}  // namespace rayfusion::cli

// A trained checkpoint as the commands that run one use it (eval, infer, export): the config it runs with,
// the model with its weights, and its TorchScript export.
#pragma once

#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>
#include <vector>

#include "core/config.h"
#include "models/depth_video_model.h"
#include "models/torchscript_export.h"
#include "train/train_options.h"

namespace rayfusion {

// Without a config file: defaults, then `embedded_yaml` (a config stored in a checkpoint or an export, named
// `source` in errors), then `overrides`. With one: defaults, the file, then `overrides`, and then every
// model.* key that the command line did not set takes the embedded config's value (logged where the file
// differs): the weights fix the network. ApplySystemConfig either way.
Config ResolveConfigWithEmbedded(const std::string& config_file, const std::vector<std::string>& overrides,
                                 const std::string& embedded_yaml, const std::string& source);
// The same with the config embedded in `checkpoint` (none when `checkpoint` is empty).
Config ResolveConfigWithCheckpoint(const std::string& config_file, const std::vector<std::string>& overrides,
                                   const std::string& checkpoint);

// Builds the model named by the config, loads the checkpoint strictly (eval.weights: the averaged weights
// where the file has them, or the trained ones) and moves it to system.device. Logs when the averaged
// weights were loaded, when the checkpoint was trained as another model, and each model.* key that differs
// from the checkpoint's own config.
DepthVideoModel LoadModelFromCheckpoint(const Config& cfg, const std::string& checkpoint);

// `rayfusion export`: the checkpoint's per-frame step traced on the CPU (system.device is set to cpu, with
// a warning when it was not) for one input size and written to `output` atomically. Returns the file's
// metadata with file, file_bytes, export_time_s and checkpoint added. Throws when the model is not a
// RayFusionModel.
nlohmann::json ExportCheckpointTorchScript(Config cfg, const std::string& checkpoint,
                                           const TorchScriptExportOptions& size, const std::filesystem::path& output);

}  // namespace rayfusion

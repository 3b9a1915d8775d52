#include "train/checkpoint_model.h"

#include <spdlog/spdlog.h>

#include <chrono>

#include "config/config_tree.h"
#include "core/config_source.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "core/renamed_config_keys.h"
#include "core/system_info.h"
#include "models/model_registry.h"
#include "models/rayfusion_model.h"
#include "train/checkpoint.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

// Defaults, then a config embedded in a checkpoint or an export; keys it predates take the value they had
// before they existed (core/renamed_config_keys.h).
Config EmbeddedConfig(const std::string& embedded_yaml, const std::string& source) {
  Config cfg = DefaultConfig();
  cfg.MergeYamlText(embedded_yaml, source + " (embedded config)");
  for (const auto& [key, value] : ValuesBeforeConfigKeysExisted()) {
    if (cfg.Entry(key).source != "default") continue;
    cfg.Set(key, value, source + " (embedded config, written before " + key + " existed)");
  }
  return cfg;
}

// Whether `key` configures the trained network, so that a checkpoint's embedded value is the one that holds:
// every model.* key but model.sample_accumulation.*, which shapes the network's input (sample_accumulation.h),
// so that a config file says how a recording is run.
bool IsTrainedNetworkKey(const std::string& key) {
  return key.rfind("model.", 0) == 0 && key.rfind("model.sample_accumulation.", 0) != 0;
}

}  // namespace

Config ResolveConfigWithEmbedded(const std::string& config_file, const std::vector<std::string>& overrides,
                                 const std::string& embedded_yaml, const std::string& source) {
  const bool from_file = !config_file.empty() || embedded_yaml.empty();
  Config cfg = from_file ? LoadConfig(config_file, overrides) : EmbeddedConfig(embedded_yaml, source);
  if (!from_file) {
    cfg.MergeOverrides(overrides);
  } else if (!embedded_yaml.empty()) {
    // The weights were trained as the embedded model.*: a config file names the data and the evaluation, not
    // the network (a file's other model keys would fail the strict load or silently change the planes).
    // Only the command line changes a model key of a trained model (IsTrainedNetworkKey).
    const Config trained = EmbeddedConfig(embedded_yaml, source);
    for (const auto& [key, entry] : trained.Entries()) {
      if (!IsTrainedNetworkKey(key)) continue;
      const ConfigEntry& current = cfg.Entry(key);
      if (current.source == kCommandLineSource || current.value == entry.value) continue;
      spdlog::info("{}: {} = {} as trained ({} says {})", source, key, trained.ToYamlValue(key), current.source,
                   cfg.ToYamlValue(key));
      cfg.Set(key, entry.value, source + " (embedded config)");
    }
  }
  ApplySystemConfig(cfg);
  return cfg;
}

Config ResolveConfigWithCheckpoint(const std::string& config_file, const std::vector<std::string>& overrides,
                                   const std::string& checkpoint) {
  return ResolveConfigWithEmbedded(config_file, overrides,
                                   checkpoint.empty() ? "" : ReadCheckpointInfo(checkpoint).config_yaml, checkpoint);
}

DepthVideoModel LoadModelFromCheckpoint(const Config& cfg, const std::string& checkpoint) {
  DepthVideoModel model = BuildModel(cfg);
  const CheckpointInfo info = LoadCheckpoint(checkpoint, *model, nullptr, /*restore_rng=*/false,
                                             ParseCheckpointWeights(ReadOptions<CheckpointLoadOptions>(cfg).weights));
  if (info.loaded_averaged)
    spdlog::info("{}: the averaged weights (train.ema_decay; eval.weights=trained loads the trained ones)", checkpoint);
  if (info.model_name != model->Name())
    spdlog::info("checkpoint trained as '{}' evaluated as '{}'", info.model_name, model->Name());
  // The network's weights do not depend on every model.* key (the plane count and depth range change no
  // shape), so a checkpoint can load into a differently configured model: say so, key by key.
  const Config trained = EmbeddedConfig(info.config_yaml, checkpoint);
  for (const auto& [key, entry] : cfg.Entries()) {
    if (!IsTrainedNetworkKey(key) || key == "model.name") continue;
    if (trained.Entry(key).value != entry.value)
      spdlog::warn("{}: trained with {} = {}, now run with {}: results may not match the trained model", checkpoint, key,
                   trained.ToYamlValue(key), cfg.ToYamlValue(key));
  }
  const torch::Device device(ReadOptions<SystemOptions>(cfg).device == "cuda" ? torch::kCUDA : torch::kCPU);
  model->to(device);
  return model;
}

nlohmann::json ExportCheckpointTorchScript(Config cfg, const std::string& checkpoint,
                                           const TorchScriptExportOptions& size, const fs::path& output) {
  if (const std::string device = ReadOptions<SystemOptions>(cfg).device; device != "cpu") {
    spdlog::warn("export: traced on the CPU (system.device = {} ignored); the file runs on the CPU", device);
    cfg.Set("system.device", std::string("cpu"), "rayfusion export");
  }
  DepthVideoModel model = LoadModelFromCheckpoint(cfg, checkpoint);
  auto* rayfusion_model = dynamic_cast<RayFusionModelImpl*>(model.get());
  RAYFUSION_CHECK(rayfusion_model, "rayfusion export: model '", model->Name(), "' is not a RayFusionModel");
  const auto start = std::chrono::steady_clock::now();
  const TorchScriptMetadata metadata = ExportTorchScript(*rayfusion_model, size, cfg.ToYaml(false), output);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  nlohmann::json summary = nlohmann::json::parse(metadata.ToJson());
  summary["file"] = output.string();
  summary["file_bytes"] = static_cast<int64_t>(fs::file_size(output));
  summary["export_time_s"] = seconds;
  summary["checkpoint"] = checkpoint;
  spdlog::info("export: wrote {} ({:.1f} MiB) in {:.1f} s", output.string(), summary["file_bytes"].get<double>() / (1 << 20),
               seconds);
  return summary;
}

}  // namespace rayfusion

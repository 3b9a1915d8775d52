// `rayfusion eval`: streams every sequence of a split in order (fused state carried frame to frame) and
// writes metrics.json, per_frame.csv and, on request, colourised depth / error maps of the first frames.
#include <spdlog/spdlog.h>

#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/command.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/system_info.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"
#include "eval/depth_visualization.h"
#include "eval/interpolation_baselines.h"
#include "eval/sequence_evaluator.h"
#include "models/model_registry.h"
#include "train/checkpoint.h"

namespace rayfusion::cli {

namespace fs = std::filesystem;

Config ResolveConfigWithCheckpoint(const ConfigOptions& options, const std::string& checkpoint) {
  if (!options.config_file.empty() || checkpoint.empty()) return ResolveConfig(options);
  // No --config: the checkpoint's own resolved config, then the overrides.
  Config cfg = Config::Defaults();
  cfg.MergeYamlText(ReadCheckpointInfo(checkpoint).config_yaml, checkpoint + " (embedded config)");
  cfg.MergeOverrides(options.overrides);
  ApplySystemConfig(cfg);
  return cfg;
}

DepthVideoModel LoadModelFromCheckpoint(const Config& cfg, const std::string& checkpoint) {
  DepthVideoModel model = BuildModel(cfg);
  const CheckpointInfo info = LoadCheckpoint(checkpoint, *model, nullptr, /*restore_rng=*/false);
  if (info.model_name != model->Name())
    spdlog::info("checkpoint trained as '{}' evaluated as '{}'", info.model_name, model->Name());
  // The network's weights do not depend on every model.* key (the plane count and depth range change no
  // shape), so a checkpoint can load into a differently configured model: say so, key by key.
  Config trained = Config::Defaults();
  trained.MergeYamlText(info.config_yaml, checkpoint + " (embedded config)");
  for (const auto& [key, entry] : cfg.Entries()) {
    if (key.rfind("model.", 0) != 0 || key == "model.name") continue;
    if (trained.Entry(key).value != entry.value)
      spdlog::warn("{}: trained with {} = {}, now run with {}: results may not match the trained model", checkpoint, key,
                   trained.ToYamlValue(key), cfg.ToYamlValue(key));
  }
  const torch::Device device(cfg.GetString("system.device") == "cuda" ? torch::kCUDA : torch::kCPU);
  model->to(device);
  return model;
}

namespace {

nlohmann::json MetricsToJson(const EvaluationResult& r, const MetricOptions& m) {
  return {{"method", r.method},
          {"mae", r.mean.mae},
          {"rmse", r.mean.rmse},
          {"imae", r.mean.imae},
          {"irmse", r.mean.irmse},
          {"rel", r.mean.rel},
          {"delta1", r.mean.delta1},
          {"delta2", r.mean.delta2},
          {"delta3", r.mean.delta3},
          {"frames", r.frames},
          {"units", {{"mae", m.DistanceUnit()}, {"rmse", m.DistanceUnit()}, {"imae", m.InverseUnit()}, {"irmse", m.InverseUnit()}}},
          {"eval_range_m", {m.depth_min_m, m.depth_max_m}},
          {"time_per_frame_s", r.mean_time_s},
          {"peak_rss_mib", PeakResidentMemoryMiB()},
          {"notes", r.notes}};
}

std::string PerFrameCsv(const EvaluationResult& r) {
  std::string csv = "sequence,frame,index,fused,sparse_points,valid_pixels,mae,rmse,imae,irmse,rel,delta1,time_s\n";
  for (const auto& f : r.per_frame) {
    csv += StrCat(f.sequence_id, ",", f.frame_id, ",", f.index, ",", f.fused ? 1 : 0, ",", f.sparse_points, ",",
                  f.metrics.valid_pixels, ",", f.metrics.mae, ",", f.metrics.rmse, ",", f.metrics.imae, ",",
                  f.metrics.irmse, ",", f.metrics.rel, ",", f.metrics.delta1, ",", f.time_s, "\n");
  }
  return csv;
}

}  // namespace

void AddEvalCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("eval", "Evaluate a checkpoint (or an interpolation baseline) on a dataset split");
  auto options = std::make_shared<ConfigOptions>();
  auto checkpoint = std::make_shared<std::string>();
  auto baseline = std::make_shared<std::string>();
  auto output = std::make_shared<std::string>();
  auto split = std::make_shared<std::string>("test");
  auto single_view = std::make_shared<bool>(false);
  auto save_images = std::make_shared<int>(0);
  AddConfigOptions(cmd, options.get());
  cmd->add_option("--checkpoint", *checkpoint, "checkpoint to evaluate (its embedded config is used when --config is omitted)");
  cmd->add_option("--baseline", *baseline, "evaluate an interpolation baseline instead: nearest | ip_basic");
  cmd->add_option("-o,--output", *output, "folder for metrics.json, per_frame.csv and images")->required();
  cmd->add_option("--split", *split, "split to evaluate: train | val | test (default test)");
  cmd->add_flag("--single-view", *single_view, "drop the fused state every frame (the paper's single-view rows)");
  cmd->add_option("--save-images", *save_images, "write colourised depth / error pngs for the first N frames");
  cmd->callback([=]() {
    RAYFUSION_CHECK(checkpoint->empty() != baseline->empty(), "rayfusion eval: give exactly one of --checkpoint CKPT or --baseline NAME");
    Config cfg = ResolveConfigWithCheckpoint(*options, *checkpoint);
    if (*single_view) cfg.Set("eval.single_view", true, "--single-view");
    EnsureDirectory(*output);
    cfg.Save((fs::path(*output) / "config.yaml").string());
    const auto dataset = BuildDataset(cfg, ParseSplit(*split));
    RAYFUSION_CHECK(dataset->TotalFrames() > 0, "data.root '", cfg.GetString("data.root"), "' has no frames in split '", *split, "'");
    for (const auto& note : dataset->Notes()) spdlog::info("data: {}", note);
    const SparseSampler sampler(SparseSamplerOptions::FromConfig(cfg, true));
    const EvaluationOptions eval_options = EvaluationOptions::FromConfig(cfg);
    const VisualizationOptions vis = VisualizationOptions::FromConfig(cfg);
    int written = 0;
    const int64_t total = dataset->TotalFrames();
    int64_t seen = 0;
    FrameCallback callback = [&](const Frame& frame, const torch::Tensor& depth, const torch::Tensor&, const FrameResult& fr) {
      ++seen;
      if (seen % 20 == 0 || seen == total) spdlog::info("eval: {}/{} frames", seen, total);
      if (written >= *save_images) return;
      ++written;
      const cv::Mat pred = DepthTensorToMat(depth);
      const fs::path dir = fs::path(*output) / "images";
      const std::string stem = StrCat(frame.sequence_id, "_", frame.frame_id);
      std::string safe = stem;
      std::replace(safe.begin(), safe.end(), '/', '_');
      const ColorRange range = vis.RangeFor(frame.gt_depth_m.empty() ? pred : frame.gt_depth_m);
      WriteImageAtomic((dir / (safe + "_depth.png")).string(), ColorizeDepth(pred, range));
      if (!frame.gt_depth_m.empty()) {
        WriteImageAtomic((dir / (safe + "_gt.png")).string(), ColorizeDepth(frame.gt_depth_m, range));
        WriteImageAtomic((dir / (safe + "_error.png")).string(),
                         ColorizeError(pred, frame.gt_depth_m, 0.1 * (range.max_m - range.min_m) + 1e-3));
      }
      (void)fr;
    };
    EvaluationResult result;
    if (!checkpoint->empty()) {
      DepthVideoModel model = LoadModelFromCheckpoint(cfg, *checkpoint);
      result = EvaluateModel(*model, *dataset, sampler, eval_options, callback);
    } else {
      result = EvaluateBaseline(*baseline, *dataset, sampler, eval_options, cfg.GetDouble("model.depth_max_m"), callback);
    }
    const nlohmann::json metrics = MetricsToJson(result, eval_options.metric);
    AtomicWriteFile(fs::path(*output) / "metrics.json", metrics.dump(2) + "\n");
    AtomicWriteFile(fs::path(*output) / "per_frame.csv", PerFrameCsv(result));
    std::cout << metrics.dump(2) << "\n";
  });
}

}  // namespace rayfusion::cli

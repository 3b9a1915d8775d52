// `rayfusion eval`: streams every sequence of a split in order (fused state carried frame to frame) and
// writes metrics.json, per_frame.csv and, on request, depth / error maps of the first frames (colour pngs and
// float32 .npy in metres, eval/eval_images.h) and 3D reconstruction metrics (TSDF meshes fused from the
// completed and the GT depth, needs Open3D).
#include <spdlog/spdlog.h>

#include <cmath>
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
#include "eval/eval_images.h"
#include "eval/interpolation_baselines.h"
#include "eval/sequence_evaluator.h"
#include "eval/tsdf_reconstruction.h"
#include "models/model_registry.h"
#include "train/checkpoint.h"

namespace rayfusion::cli {

namespace fs = std::filesystem;

Config ResolveConfigWithEmbedded(const ConfigOptions& options, const std::string& embedded_yaml, const std::string& source) {
  if (!options.config_file.empty() || embedded_yaml.empty()) return ResolveConfig(options);
  Config cfg = Config::Defaults();
  cfg.MergeYamlText(embedded_yaml, source + " (embedded config)");
  cfg.MergeOverrides(options.overrides);
  ApplySystemConfig(cfg);
  return cfg;
}

Config ResolveConfigWithCheckpoint(const ConfigOptions& options, const std::string& checkpoint) {
  if (!options.config_file.empty() || checkpoint.empty()) return ResolveConfig(options);
  // No --config: the checkpoint's own resolved config, then the overrides.
  return ResolveConfigWithEmbedded(options, ReadCheckpointInfo(checkpoint).config_yaml, checkpoint);
}

DepthVideoModel LoadModelFromCheckpoint(const Config& cfg, const std::string& checkpoint) {
  DepthVideoModel model = BuildModel(cfg);
  const CheckpointInfo info = LoadCheckpoint(checkpoint, *model, nullptr, /*restore_rng=*/false,
                                             ParseCheckpointWeights(cfg.GetString("eval.weights")));
  if (info.loaded_averaged)
    spdlog::info("{}: the averaged weights (train.ema_decay; eval.weights=trained loads the trained ones)", checkpoint);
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

// JSON has no infinity: a distance that is infinite (nothing reconstructed) or undefined is null.
nlohmann::json Number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

nlohmann::json ReconstructionToJson(const ReconstructionMetrics& m) {
  return {{"accuracy_m", Number(m.accuracy_m)},   {"completeness_m", Number(m.completeness_m)},
          {"chamfer_m", Number(m.chamfer_m)},     {"precision", Number(m.precision)},
          {"recall", Number(m.recall)},           {"fscore", Number(m.fscore)},
          {"pred_points", m.pred_points},         {"gt_points", m.gt_points},
          {"pred_vertices", m.pred_vertices},     {"gt_vertices", m.gt_vertices}};
}

nlohmann::json ReconstructionBlock(const std::vector<SequenceReconstruction>& sequences, const TsdfOptions& o,
                                   const fs::path& output) {
  nlohmann::json per_sequence = nlohmann::json::array();
  int64_t scored = 0;
  double time_s = 0.0;
  for (const auto& s : sequences) {
    nlohmann::json j = {{"sequence", s.sequence_id},
                        {"frames_integrated", s.frames_integrated},
                        {"frames_without_pose", s.frames_without_pose},
                        {"frames_without_gt", s.frames_without_gt},
                        {"time_s", s.time_s}};
    if (s.error.empty()) {
      j.update(ReconstructionToJson(s.metrics));
      ++scored;
    } else {
      j["error"] = s.error;
    }
    if (!s.pred_mesh.empty()) {
      j["pred_mesh"] = fs::relative(s.pred_mesh, output).string();
      j["gt_mesh"] = fs::relative(s.gt_mesh, output).string();
    }
    time_s += s.time_s;
    per_sequence.push_back(std::move(j));
  }
  return {{"mean", ReconstructionToJson(MeanReconstructionMetrics(sequences))},
          {"sequences_scored", scored},
          {"sequences", per_sequence},
          {"voxel_size_m", o.voxel_size_m},
          {"truncation_m", o.truncation_m},
          {"max_depth_m", o.max_depth_m},
          {"fscore_threshold_m", o.fscore_threshold_m},
          {"downsample_m", o.downsample_m},
          {"mask_pred_to_gt", o.mask_pred_to_gt},
          {"units", {{"accuracy_m", "m"}, {"completeness_m", "m"}, {"chamfer_m", "m"}, {"precision", "fraction"},
                     {"recall", "fraction"}, {"fscore", "fraction"}}},
          {"convention",
           "points = mesh vertices thinned on a downsample_m grid; accuracy = mean pred->GT distance, completeness = "
           "mean GT->pred, chamfer = their mean, precision / recall = fraction of pred / GT points closer than "
           "fscore_threshold_m, F = 2PR/(P+R); mean = average over scored sequences; null distance = nothing "
           "reconstructed; frames without a valid pose are not integrated"},
          {"open3d_version", Open3DVersion()},
          {"time_s", time_s}};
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
  auto reconstruction = std::make_shared<bool>(false);
  AddConfigOptions(cmd, options.get());
  cmd->add_option("--checkpoint", *checkpoint, "checkpoint to evaluate (its embedded config is used when --config is omitted)");
  cmd->add_option("--baseline", *baseline, "evaluate an interpolation baseline instead: nearest | ip_basic");
  cmd->add_option("-o,--output", *output, "folder for metrics.json, per_frame.csv and images")->required();
  cmd->add_option("--split", *split, "split to evaluate: train | val | test (default test)");
  cmd->add_flag("--single-view", *single_view, "drop the fused state every frame (the paper's single-view rows)");
  cmd->add_option("--save-images", *save_images, "for the first N frames write depth / GT / error pngs and float32 .npy maps (metres) into OUTPUT/images");
  cmd->add_flag("--reconstruction", *reconstruction,
                "also fuse TSDF meshes of the completed and the GT depth and report 3D metrics "
                "(= eval.reconstruction.enabled=true; needs a build with Open3D)");
  cmd->callback([=]() {
    RAYFUSION_CHECK(checkpoint->empty() != baseline->empty(), "rayfusion eval: give exactly one of --checkpoint CKPT or --baseline NAME");
    Config cfg = ResolveConfigWithCheckpoint(*options, *checkpoint);
    if (*single_view) cfg.Set("eval.single_view", true, "--single-view");
    if (*reconstruction) cfg.Set("eval.reconstruction.enabled", true, "--reconstruction");
    const bool reconstruct = cfg.GetBool("eval.reconstruction.enabled");
    RAYFUSION_CHECK(!reconstruct || Open3DAvailable(), "eval.reconstruction.enabled: ", Open3DMissingMessage());
    const TsdfOptions tsdf_options = reconstruct ? TsdfOptions::FromConfig(cfg) : TsdfOptions{};
    EnsureDirectory(*output);
    cfg.Save((fs::path(*output) / "config.yaml").string());
    const auto dataset = BuildDataset(cfg, ParseSplit(*split));
    RAYFUSION_CHECK(dataset->TotalFrames() > 0, "data.root '", cfg.GetString("data.root"), "' has no frames in split '", *split, "'");
    for (const auto& note : dataset->Notes()) spdlog::info("data: {}", note);
    const SparseSampler sampler(SparseSamplerOptions::FromConfig(cfg, true));
    const EvaluationOptions eval_options = EvaluationOptions::FromConfig(cfg);
    const VisualizationOptions vis = VisualizationOptions::FromConfig(cfg);
    std::unique_ptr<SequenceReconstructions> reconstructions;
    if (reconstruct)
      reconstructions = std::make_unique<SequenceReconstructions>(
          tsdf_options, cfg.GetBool("eval.reconstruction.save_meshes") ? fs::path(*output) / "meshes" : fs::path());
    int written = 0;
    const int64_t total = dataset->TotalFrames();
    int64_t seen = 0;
    FrameCallback callback = [&](const Frame& frame, const torch::Tensor& depth, const torch::Tensor& confidence,
                                 const FrameResult&) {
      ++seen;
      if (seen % 20 == 0 || seen == total) spdlog::info("eval: {}/{} frames", seen, total);
      if (!reconstructions && written >= *save_images) return;
      const cv::Mat pred = DepthTensorToMat(depth);
      if (reconstructions) reconstructions->AddFrame(frame, pred);
      if (written >= *save_images) return;
      ++written;
      // A baseline's confidence is a constant 1 (it has none): not worth a map.
      const bool has_confidence = checkpoint->empty() ? false : confidence.defined();
      WriteEvalImages(fs::path(*output) / "images",
                      {EvalImageStem(frame.sequence_id, frame.frame_id), frame.rgb, pred, frame.gt_depth_m,
                       frame.sparse_depth_m, has_confidence ? DepthTensorToMat(confidence) : cv::Mat()},
                      vis);
    };
    EvaluationResult result;
    if (!checkpoint->empty()) {
      DepthVideoModel model = LoadModelFromCheckpoint(cfg, *checkpoint);
      result = EvaluateModel(*model, *dataset, sampler, eval_options, callback);
    } else {
      result = EvaluateBaseline(*baseline, *dataset, sampler, eval_options, cfg.GetDouble("model.depth_max_m"), callback);
    }
    nlohmann::json metrics = MetricsToJson(result, eval_options.metric);
    metrics["data_notes"] = dataset->Notes();  // frames the reader left out, and why
    if (reconstructions) {
      const auto& sequences = reconstructions->Finish();
      for (const auto& seq : sequences)
        if (!seq.error.empty()) spdlog::warn("reconstruction: sequence '{}' not scored: {}", seq.sequence_id, seq.error);
      metrics["reconstruction"] = ReconstructionBlock(sequences, tsdf_options, *output);
    }
    AtomicWriteFile(fs::path(*output) / "metrics.json", metrics.dump(2) + "\n");
    AtomicWriteFile(fs::path(*output) / "per_frame.csv", PerFrameCsv(result));
    std::cout << metrics.dump(2) << "\n";
  });
}

}  // namespace rayfusion::cli
